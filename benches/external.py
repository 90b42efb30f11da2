"""Benchmark: one external Python controller driving one vehicle of a
55-vehicle, 1 km ring for one simulated hour, against SUMO doing the same
job (TraCI and libsumo, eclipse-sumo 1.28) in the same run.

Each step the controller reads the controlled vehicle's speed and its
leader's gap and speed and commands a constant-time-gap law. Needs
``pip install ./clients/python eclipse-sumo==1.28.0 traci==1.28.0
libsumo==1.28.0`` and a release build::

    cargo build --release && python3 benches/external.py
"""

import math
import os
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), ".."))
PLATOON = os.path.join(ROOT, "target", "release", "platoon")
STEPS, DT, N, LENGTH = 36_000, 0.1, 55, 1000.0


def ctg(gap, v, leader_v):
    return 0.1 * (gap - v * 1.1 - 2.0) + 0.98 * (leader_v - v)


def platoon_rate():
    import platoon_client
    from platoon_client.env import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    launch = subprocess.Popen(
        [PLATOON, "launch", os.path.join(ROOT, "launch", "ring.toml"), "--no-record", "--run", "bench-ext",
         "--external", "3", "--listen", endpoint, "--set", "warmup=100"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    started = time.perf_counter()
    with platoon_client.connect("bench-ext", endpoint) as run:
        run.drive(lambda o: ctg(o.gap, o.v, o.predecessor_v))
    wall = time.perf_counter() - started
    err = launch.communicate()[1]
    rate = float(re.search(r"(\d+) steps/s", err).group(1))
    return rate, STEPS / wall


def sumo_files(folder):
    radius = LENGTH / (2 * math.pi)
    corners = [(radius * math.cos(a), radius * math.sin(a)) for a in (0, math.pi / 2, math.pi, 3 * math.pi / 2)]
    with open(os.path.join(folder, "ring.nod.xml"), "w") as f:
        f.write("<nodes>\n")
        for i, (x, y) in enumerate(corners):
            f.write(f'  <node id="n{i}" x="{x:.3f}" y="{y:.3f}"/>\n')
        f.write("</nodes>\n")
    with open(os.path.join(folder, "ring.edg.xml"), "w") as f:
        f.write("<edges>\n")
        for i in range(4):
            a0, a1 = i * math.pi / 2, (i + 1) * math.pi / 2
            shape = " ".join(
                f"{radius * math.cos(a0 + (a1 - a0) * s / 16):.3f},{radius * math.sin(a0 + (a1 - a0) * s / 16):.3f}"
                for s in range(17)
            )
            f.write(f'  <edge id="e{i}" from="n{i}" to="n{(i + 1) % 4}" numLanes="1" speed="33.3" shape="{shape}"/>\n')
        f.write("</edges>\n")
    subprocess.run(["netconvert", "-n", "ring.nod.xml", "-e", "ring.edg.xml", "-o", "ring.net.xml", "--no-turnarounds"],
                   cwd=folder, check=True, capture_output=True)
    laps = " ".join(["e0 e1 e2 e3"] * 200)
    with open(os.path.join(folder, "ring.rou.xml"), "w") as f:
        f.write('<routes>\n  <vType id="car" length="5" minGap="2" carFollowModel="IDM"/>\n')
        f.write(f'  <route id="r" edges="{laps}"/>\n')
        for i in range(N):
            lane_pos = (i * LENGTH / N) % (LENGTH / 4)
            edge = int(i * LENGTH / N // (LENGTH / 4))
            f.write(f'  <vehicle id="v{i}" type="car" route="r" depart="0" departPos="{lane_pos:.2f}" '
                    f'departSpeed="0" departLane="0"/>\n'.replace('route="r"', f'route="r{edge}"'))
        f.write("</routes>\n")
    # One route per starting edge: the same laps from there.
    text = open(os.path.join(folder, "ring.rou.xml")).read()
    routes = "".join(
        f'  <route id="r{e}" edges="{" ".join((["e0", "e1", "e2", "e3"] * 201)[e:e + 800])}"/>\n' for e in range(4)
    )
    text = text.replace(f'  <route id="r" edges="{laps}"/>\n', routes)
    with open(os.path.join(folder, "ring.rou.xml"), "w") as f:
        f.write(text)
    return ["-n", "ring.net.xml", "-r", "ring.rou.xml", "--step-length", str(DT), "--no-step-log", "true",
            "--no-warnings", "true", "--collision.action", "none"]


def sumo_rate(module, folder, options):
    binary = "sumo"
    os.chdir(folder)
    module.start([binary] + options)
    for _ in range(10):  # every vehicle in
        module.simulationStep()
    controlled = "v3"
    started = time.perf_counter()
    for _ in range(STEPS):
        v = module.vehicle.getSpeed(controlled)
        leader = module.vehicle.getLeader(controlled, 200.0)
        if leader:
            leader_v = module.vehicle.getSpeed(leader[0])
            module.vehicle.setSpeed(controlled, max(0.0, v + DT * ctg(leader[1], v, leader_v)))
        module.simulationStep()
    elapsed = time.perf_counter() - started
    module.close()
    return STEPS / elapsed


def main():
    import libsumo
    import traci

    platoon_lockstep, platoon_wall = platoon_rate()
    with tempfile.TemporaryDirectory() as folder:
        options = sumo_files(folder)
        here = os.getcwd()
        traci_rate = sumo_rate(traci, folder, options)
        libsumo_rate = sumo_rate(libsumo, folder, options)
        os.chdir(here)
    print(f"platoon + Python controller: {platoon_lockstep:.0f} steps/s (lockstep), {platoon_wall:.0f} steps/s (wall, with start-up)")
    print(f"SUMO TraCI:                  {traci_rate:.0f} steps/s")
    print(f"SUMO libsumo:                {libsumo_rate:.0f} steps/s")
    print(f"ratio to TraCI {platoon_lockstep / traci_rate:.2f}, to libsumo {platoon_lockstep / libsumo_rate:.2f}")


if __name__ == "__main__":
    sys.exit(main())
