"""Stern et al. (2018) on a Sugiyama-size ring: 22 vehicles on 230 m, all
human drivers (IDM) but vehicle 0, which a wave-dampening controller drives
from Python. A brake of vehicle 5 (-3 m/s² for 3 s at t = 60 s) starts a
stop-and-go wave. For each case: the human drivers' speed standard
deviation and braking events after the warm-up, their fuel, and a
space-time figure.

    cargo build --release && pip install ./clients/python
    python3 clients/python/examples/stern2018.py [OUT_DIR]

Writes ``OUT_DIR/stern-<case>.{png,svg}`` (default ``results/stern2018``) and
prints the table of docs/external.md.
"""

import csv
import json
import os
import statistics
import subprocess
import sys

import platoon_client
from platoon_client.controllers import FollowerStopper, PISaturation
from platoon_client.env import find_platoon, free_port

SETS = [
    "vehicles=22", "ring_length=230", "penetration=0", "duration=600", "warmup=120",
    "perturbation.vehicle=5", "perturbation.at=60", "perturbation.duration=3", "perturbation.accel=-3",
]
WARMUP = 120.0
BRAKING = -0.5  # m/s²: a braking event is a human driver's deceleration crossing this


def platoon(*args):
    return subprocess.run([find_platoon(), *args], check=True, capture_output=True, text=True).stdout


def with_sets(*args):
    out = list(args)
    for s in SETS:
        out += ["--set", s]
    return out


def human_only(recording):
    platoon(*with_sets("run", "launch/ring.toml", "--record", recording, "--run", "stern-humans"))


def controlled(recording, controller, run_id):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    launch = subprocess.Popen(
        [find_platoon(), *with_sets("launch", "launch/ring.toml", "--external", "0", "--listen", endpoint,
                                    "--run", run_id, "--record", recording)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with platoon_client.connect(run_id, endpoint) as run:
        run.drive({0: controller})
    if launch.wait() != 0:
        raise RuntimeError(launch.stderr.read())


def figures(recording, folder, case):
    """Speed std dev (m/s), braking events and fuel (g/km) of vehicles 1-21."""
    table = os.path.join(folder, f"{case}.csv")
    platoon("export", recording, "--format", "csv", "--out", table)
    speeds, events, previous = [], 0, {}
    with open(table) as f:
        for row in csv.DictReader(f):
            vehicle, t, a = int(row["id"]), float(row["t"]), float(row["a"])
            if vehicle == 0 or t <= WARMUP:
                previous[vehicle] = a
                continue
            speeds.append(float(row["v"]))
            if a < BRAKING <= previous.get(vehicle, 0.0):
                events += 1
            previous[vehicle] = a
    os.remove(table)
    per_vehicle = json.loads(platoon("analyze", recording, "--json", "--per-vehicle"))["per_vehicle"]
    fuel = statistics.mean(v["fuel_g_per_km"] for v in per_vehicle[1:])
    for ext in ("png", "svg"):
        platoon("plot", recording, "--kind", "space-time", "--out", os.path.join(folder, f"stern-{case}.{ext}"))
    return statistics.pstdev(speeds), statistics.mean(speeds), events, fuel


def main():
    folder = sys.argv[1] if len(sys.argv) > 1 else os.path.join("results", "stern2018")
    os.makedirs(folder, exist_ok=True)
    cases = {
        "humans": ("human drivers only (vehicle 0 on IDM)", None),
        "followerstopper": ("FollowerStopper, U = 2.5 m/s", FollowerStopper(desired=2.5)),
        "pi": ("PI with saturation", PISaturation()),
    }
    print("| vehicle 0 | HV speed std dev (m/s) | HV mean speed (m/s) | HV braking events | HV fuel (g/km) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for case, (label, controller) in cases.items():
        recording = os.path.join(folder, f"{case}.mcap")
        if controller is None:
            human_only(recording)
        else:
            controlled(recording, controller, f"stern-{case}")
        std, mean, events, fuel = figures(recording, folder, case)
        print(f"| {label} | {std:.3f} | {mean:.3f} | {events} | {fuel:.1f} |")


if __name__ == "__main__":
    main()
