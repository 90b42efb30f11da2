"""One Gymnasium episode: vehicle 3 of a 55-vehicle ring keeps its speed
unless it is closer than 10 m to its predecessor.

    python3 clients/python/examples/gym_episode.py
"""

from platoon_client.env import PlatoonEnv

env = PlatoonEnv("launch/ring.toml", external=[3], sets=["duration=60", "warmup=10"], keep_recording=True)
obs, info = env.reset(seed=1)
total, truncated = 0.0, False
while not truncated:
    action = [-0.5 if gap < 10.0 else 0.0 for gap in obs[:, 2]]
    obs, reward, terminated, truncated, info = env.step(action)
    total += reward
print(f"{info['step']} steps, return {total:.1f}")
print(f"mean speed {info['summary']['mean_speed']:.3f} m/s, fuel {info['summary']['fuel_g_per_km']:.1f} g/km")
print(f"recording: {info['recording']}")
env.close()
