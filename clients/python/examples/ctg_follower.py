"""Drive external vehicles of a running launch with the CTG follower law
(Eq. 10, time gap 0.6 s), computed in Python.

    platoon launch launch/ring.toml --set strategy=CTG-CTG --set duration=600 \\
        --set warmup=100 --external 23 \\
        --listen tcp/127.0.0.1:7447 --run demo &
    python3 clients/python/examples/ctg_follower.py demo tcp/127.0.0.1:7447

The recording is then byte-identical to the same run without --external.
"""

import sys

import platoon_client


def ctg(o):
    return 0.1 * (o.gap - o.v * 0.6 - 2.0) + 0.98 * (o.predecessor_v - o.v) + 0.7 * o.predecessor_a


run_id, endpoint = sys.argv[1], sys.argv[2]
with platoon_client.connect(run_id, endpoint) as run:
    print(f"driving vehicles {run.external()} of run {run_id} ({run.steps} steps)")
    print(run.drive(ctg))
