"""Watch a run as an outside observer: count its states, print one line of
JSON when it ends.

    platoon launch launch/ring.toml --observers 1 --listen tcp/127.0.0.1:7447 --run demo &
    python3 clients/python/examples/observe.py demo tcp/127.0.0.1:7447

A secured run (launch/secure/): the observer's configuration holds its
certificate, user and password, and the launcher's endpoint; its rules let
it read and announce itself, nothing more.

    python3 clients/python/examples/observe.py demo --zenoh-config launch/secure/observer.json5
"""

import argparse
import json
import threading
import time

import platoon_client

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("run")
parser.add_argument("endpoint", nargs="?", help="the launcher's --listen endpoint")
parser.add_argument("--zenoh-config", help="a Zenoh configuration (a secured run's observer.json5)")
parser.add_argument("--name", default="observe", help="the token alive/observer/<name>")
args = parser.parse_args()

seen = set()
lock = threading.Lock()


def on_state(state):
    with lock:
        seen.add((state.id, state.step))


with platoon_client.connect(args.run, args.endpoint, config_file=args.zenoh_config) as run:
    subscriber = run.states(on_state)
    run.announce(f"observer/{args.name}")
    end = run.wait()
    # Stop may overtake the last states on their way here (they come from
    # the vehicles' hosts, Stop from the clock): give them a moment. The
    # clock waits for this observer's token to go before it closes.
    deadline = time.monotonic() + 2.0
    while len(seen) < run.vehicles * (run.steps + 1) and time.monotonic() < deadline:
        time.sleep(0.01)
    with lock:
        steps = sorted({step for _, step in seen})
        print(
            json.dumps(
                {
                    "run": args.run,
                    "end": end[0] if end else None,
                    "vehicles": run.vehicles,
                    "states": len(seen),
                    "first_step": steps[0] if steps else None,
                    "last_step": steps[-1] if steps else None,
                }
            )
        )
