"""The Python client against the real launcher: a Python controller that
implements the CTG law gives the built-in run's recording byte for byte, and
the Gymnasium environment passes Gymnasium's checker and reports the summary
that ``platoon analyze`` finds in its recording, and the client follows the
run's lifecycle (LifecycleTest: a killed launcher, an unclosed script, a
failed start, bad commands, a second controller, fork).

Needs ``$PLATOON`` (the executable; ``cargo test`` sets it) and the ``mcap``
package (tests/requirements.txt)."""

import functools
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import unittest

from mcap.reader import make_reader

import platoon_client
from platoon_client import RunFailed
from platoon_client.env import PlatoonEnv, find_platoon, free_port

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
RING = os.path.join(ROOT, "launch", "ring.toml")
SETS = ["strategy=CTG-CTG", "duration=30", "warmup=5", "delay_steps=1", "loss=0.1"]


def platoon(*args, check=True):
    result = subprocess.run([find_platoon(), *args], capture_output=True, text=True, cwd=ROOT)
    if check and result.returncode != 0:
        raise AssertionError(result.stderr)
    return result


def launch(run_id, *args):
    """``platoon launch`` of the ring for run ``run_id``, listening on a free
    port: the process and its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    process = subprocess.Popen(
        [find_platoon(), "launch", RING, "--run", run_id, "--listen", endpoint, "--no-record", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    return process, endpoint


def python(script, *args, timeout=60):
    """Runs ``script`` in a new interpreter; the timeout guards against a hang."""
    return subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def with_sets(*args):
    out = list(args)
    for s in SETS:
        out += ["--set", s]
    return out


def states(path):
    """Every state payload of a recording, by topic, in order."""
    by_topic = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/state"):
                by_topic.setdefault(channel.topic.split("/", 2)[2], []).append(message.data)
    return by_topic


def ctg(o):
    """Eq. (10), the CTG law of a follower (time gap 0.6 s), in the
    simulator's operation order."""
    return 0.1 * (o.gap - o.v * 0.6 - 2.0) + 0.98 * (o.predecessor_v - o.v) + 0.7 * o.predecessor_a


class ConformanceTest(unittest.TestCase):
    def test_a_python_ctg_follower_gives_the_built_in_run_byte_for_byte(self):
        with tempfile.TemporaryDirectory() as tmp:
            inline = os.path.join(tmp, "inline.mcap")
            platoon(*with_sets("run", RING, "--record", inline, "--json"))
            # Followers of the ring's block of CAVs (the roster checks it).
            followers = [23, 27]
            for hosting in ("tasks", "workers:2"):
                endpoint = f"tcp/127.0.0.1:{free_port()}"
                run_id = "py-" + hosting.replace(":", "-")
                recording = os.path.join(tmp, run_id + ".mcap")
                launch = subprocess.Popen(
                    [find_platoon(), *with_sets("launch", RING, "--json", "--hosting", hosting,
                     "--listen", endpoint, "--run", run_id, "--record", recording,
                     "--external", ",".join(map(str, followers)))],
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                )
                with platoon_client.connect(run_id, endpoint) as run:
                    self.assertEqual(run.external(), followers)
                    roles = [run.roster["vehicles"][i]["role"] for i in followers]
                    self.assertEqual(roles, ["PV", "PV"])
                    self.assertEqual(run.drive(ctg), "stopped")
                out, err = launch.communicate(timeout=60)
                self.assertEqual(launch.returncode, 0, err)
                self.assertEqual(json.loads(out)["external"], followers)
                self.assertTrue(states(recording) == states(inline), f"states differ in {hosting}")


class NodeModeTest(unittest.TestCase):
    def test_a_python_vehicle_written_from_the_protocol_gives_the_inline_run(self):
        """examples/idm_vehicle.py is vehicle 3 itself (launch --outside 3), with
        the run's tuned [idm] table from the roster."""
        import importlib.util

        spec = importlib.util.spec_from_file_location(
            "idm_vehicle", os.path.join(ROOT, "clients", "python", "examples", "idm_vehicle.py"))
        example = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(example)
        sets = ["duration=30", "warmup=5", "idm.time_headway=1.2", "idm.desired_speed=30"]
        args = [a for s in sets for a in ("--set", s)]
        with tempfile.TemporaryDirectory() as tmp:
            inline = os.path.join(tmp, "inline.mcap")
            platoon("run", RING, *args, "--record", inline)
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            recording = os.path.join(tmp, "outside.mcap")
            launch = subprocess.Popen(
                [find_platoon(), "launch", RING, *args, "--outside", "3", "--listen", endpoint,
                 "--run", "py-node", "--record", recording],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
            with platoon_client.connect("py-node", endpoint) as run:
                vehicle = example.IdmVehicle(run, 3)
                self.assertEqual(run.wait(60), ("stop", None))
                self.assertEqual(vehicle.step, 300)
            _, err = launch.communicate(timeout=60)
            self.assertEqual(launch.returncode, 0, err)
            self.assertTrue(states(recording) == states(inline), "states differ from the inline run")


class EnvironmentTest(unittest.TestCase):
    def test_the_environment_passes_gymnasiums_checker(self):
        from gymnasium.utils.env_checker import check_env

        env = PlatoonEnv(RING, external=[3], sets=["duration=5", "warmup=1"])
        try:
            check_env(env, skip_render_check=True)
        finally:
            env.close()

    def test_an_episode_reports_the_summary_its_recording_gives(self):
        with tempfile.TemporaryDirectory() as tmp:
            recording = os.path.join(tmp, "episode.mcap")
            env = PlatoonEnv(RING, external=[3, 10], sets=["duration=10", "warmup=2"], record=recording)
            try:
                obs, _ = env.reset(seed=1)
                self.assertEqual(obs.shape, (2, 9))
                steps, truncated, total = 0, False, 0.0
                while not truncated:
                    # Brake gently whenever closer than 10 m, else keep the speed.
                    action = [-0.5 if row[2] < 10.0 else 0.0 for row in obs]
                    obs, reward, terminated, truncated, info = env.step(action)
                    self.assertFalse(terminated)
                    total += reward
                    steps += 1
                self.assertEqual(steps, 100)
                summary = info["summary"]
                self.assertEqual(summary["external"], [3, 10])
                analysis = json.loads(platoon("analyze", recording, "--json").stdout)
                for key, value in summary.items():
                    self.assertEqual(analysis[key], value, key)
            finally:
                env.close()
            self.assertTrue(os.path.exists(recording), "a recording asked for is kept")


class ControllersTest(unittest.TestCase):
    """The Stern et al. (2018) controllers against hand-computed values."""

    @staticmethod
    def observation(gap, v, leader_v):
        from platoon_client.messages import Observation

        return Observation(0, 0, 0.0, 0.0, v, 0.0, gap, leader_v, 0.0, False, 0.0, 0.0, 0.0, 0, False, 0.0)

    def test_follower_stopper_regions(self):
        from platoon_client.controllers import FollowerStopper

        f = FollowerStopper(desired=8.0, dt=0.1)
        # Leader faster: dv_minus = 0, boundaries 4.5, 5.25, 6.0 m.
        self.assertEqual(f.speed(self.observation(4.0, 5.0, 6.0)), 0.0)
        self.assertAlmostEqual(f.speed(self.observation(4.875, 5.0, 6.0)), 6.0 * 0.5, places=12)
        # Third region: w + (U - w) (gap - dx2) / (dx3 - dx2) with w = v_lead = 6.
        self.assertAlmostEqual(f.speed(self.observation(5.625, 5.0, 6.0)), 6.0 + 2.0 * 0.5, places=12)
        self.assertEqual(f.speed(self.observation(7.0, 5.0, 6.0)), 8.0)
        # Leader 2 m/s slower: dx_k = dx0_k + 4 / (2 d_k) = 5.8333, 7.25, 10.
        self.assertEqual(f.speed(self.observation(5.8, 5.0, 3.0)), 0.0)
        self.assertAlmostEqual(f.speed(self.observation(8.625, 5.0, 3.0)), 3.0 + 5.0 * 0.5, places=12)
        # The command is the change to that speed over a step.
        self.assertAlmostEqual(f(self.observation(7.0, 5.0, 6.0)), (8.0 - 5.0) / 0.1, places=9)

    def test_pi_with_saturation_blends_and_filters(self):
        from platoon_client.controllers import PISaturation

        pi = PISaturation(dt=0.1)
        # First call: history [5], target = 5 + 1 * (18.5 - 7) / 23 = 5.5;
        # dx_s = max(2 * 1, 4) = 4, alpha = min((18.5 - 4) / 2, 1) = 1,
        # beta = 0.5: v_cmd = 0.5 * 5.5 + 0.5 * 5 (the previous, own speed).
        self.assertAlmostEqual(pi.speed(self.observation(18.5, 5.0, 6.0)), 5.25, places=12)
        # Close to the leader (alpha = 0, beta = 1): the leader's speed.
        self.assertAlmostEqual(pi.speed(self.observation(3.0, 5.0, 6.0)), 6.0, places=12)


class LifecycleTest(unittest.TestCase):
    """The client mirrors the run's lifecycle: it ends with the run however
    the run ends, and never outlives or blocks its interpreter."""

    SHORT = ["--set", "duration=60", "--set", "warmup=1"]

    def test_drive_ends_when_the_launcher_is_killed(self):
        launcher, endpoint = launch("py-killed", "--external", "3", *self.SHORT)

        def kill_at_step_20(o):
            if o.step == 20:
                launcher.kill()
            return 0.0

        try:
            with platoon_client.connect("py-killed", endpoint) as run:
                with self.assertRaisesRegex(RunFailed, r"^the clock left the run at step 20$"):
                    run.drive(kill_at_step_20)
        finally:
            launcher.kill()
            launcher.communicate(timeout=30)

    def test_an_env_step_ends_when_the_launcher_is_killed(self):
        env = PlatoonEnv(RING, external=[3], sets=["duration=60", "warmup=1"])
        try:
            env.reset(seed=1)
            for _ in range(5):
                env.step([0.0])
            env.launcher.kill()
            with self.assertRaisesRegex(RunFailed, r"^the clock left the run at step 5$"):
                env.step([0.0])
            self.assertIsNone(env.launcher, "the episode is over")
            with self.assertRaisesRegex(RuntimeError, "before reset"):
                env.step([0.0])
        finally:
            env.close()

    def test_a_script_that_leaves_its_connection_or_env_open_still_exits(self):
        launcher, endpoint = launch("py-unclosed", "--external", "3")
        try:
            joined = python(
                "import sys, platoon_client\n"
                "run = platoon_client.connect(sys.argv[1], sys.argv[2])\n"
                "print(run.vehicles)\n",
                "py-unclosed", endpoint)
            self.assertEqual((joined.returncode, joined.stdout), (0, "55\n"), joined.stderr)
        finally:
            launcher.kill()
            launcher.communicate(timeout=30)
        failed = python(
            "import sys\n"
            "from platoon_client.env import PlatoonEnv\n"
            "env = PlatoonEnv(sys.argv[1], external=[3], sets=['duration=60', 'warmup=1'])\n"
            "env.reset(seed=1)\n"
            "env.step([0.0])\n"
            "print(env.launcher.pid, flush=True)\n"
            "raise RuntimeError('the script fails')\n",
            RING)
        self.assertEqual(failed.returncode, 1, failed.stderr)
        self.assertIn("RuntimeError: the script fails", failed.stderr)
        # Its launcher was ended and waited for with it.
        with self.assertRaises(ProcessLookupError):
            os.kill(int(failed.stdout), 0)

    def test_a_normal_run_ends_without_a_traceback(self):
        # In workers:2 the last observation and Stop take different routes.
        launcher, endpoint = launch("py-clean", *with_sets("--external", "23", "--hosting", "workers:2"))
        follower = subprocess.run(
            [sys.executable, os.path.join(ROOT, "clients", "python", "examples", "ctg_follower.py"),
             "py-clean", endpoint], capture_output=True, text=True, timeout=60)
        _, err = launcher.communicate(timeout=60)
        self.assertEqual(launcher.returncode, 0, err)
        self.assertEqual((follower.returncode, follower.stdout.splitlines()[-1]), (0, "stopped"), follower.stderr)
        episode = python(
            "import sys\n"
            "from platoon_client.env import PlatoonEnv\n"
            "env = PlatoonEnv(sys.argv[1], external=[3], sets=['duration=10', 'warmup=1'])\n"
            "env.reset(seed=1)\n"
            "while not env.step([0.0])[3]:\n"
            "    pass\n"
            "env.close()\n",
            RING)
        self.assertEqual(episode.returncode, 0, episode.stderr)
        for stderr in (follower.stderr, episode.stderr):
            self.assertNotIn("Traceback", stderr)
            self.assertNotIn("callback error", stderr)

    def test_a_scenario_error_surfaces_at_once_and_close_stays_safe(self):
        env = PlatoonEnv(RING, external=[3], sets=["no_such_key=1"])
        started = time.monotonic()
        with self.assertRaises(RunFailed) as failure:
            env.reset()
        # The launcher's own error, at once: not the 60 s start-up patience.
        self.assertLess(time.monotonic() - started, 20)
        self.assertRegex(str(failure.exception), r"^platoon launch exited with code 2: .*no_such_key")
        self.assertIsNone(failure.exception.__context__, "one exception")
        env.close()
        env.close()
        self.assertFalse(os.path.exists(env._workdir))

    def test_the_step_timeout_is_the_launchers(self):
        env = PlatoonEnv(RING, external=[3], sets=["duration=60", "warmup=1"], step_timeout=1.0)
        try:
            env.reset(seed=1)
            env.step([0.0])  # the step-0 command: the handshake ends, the run steps
            # No command for step 1: the launcher fails the run after 1 s.
            env.launcher.wait(timeout=30)
            with self.assertRaisesRegex(RunFailed, r"^step 2: no state from vehicle\(s\) \[3\] within 1s"):
                env.step([0.0])
        finally:
            env.close()

    def test_unseeded_resets_draw_their_seeds_from_np_random(self):
        def seeds():
            env = PlatoonEnv(RING, external=[3], sets=["duration=5", "warmup=1"])
            try:
                # As the launcher's roster gives it.
                return [env.reset(seed=7)[1]["seed"], env.reset()[1]["seed"], env.reset()[1]["seed"]]
            finally:
                env.close()

        first = seeds()
        self.assertEqual(first[0], 7)
        self.assertEqual(len(set(first)), 3, "unseeded episodes differ")
        self.assertEqual(seeds(), first, "an env seeded once replays its sequence")

    def test_a_command_that_is_not_a_number_ends_the_run(self):
        launcher, endpoint = launch("py-nan", "--external", "3", *self.SHORT)
        message = "the command for vehicle 3 at step 5 is nan (not a finite number)"
        try:
            with platoon_client.connect("py-nan", endpoint) as run:
                with self.assertRaisesRegex(ValueError, "^" + re.escape(message) + "$"):
                    run.drive(lambda o: float("nan") if o.step == 5 else 0.0)
        finally:
            _, err = launcher.communicate(timeout=60)
        # The run failed at once, not by a step timeout. Its words are the
        # client's Error, unless the hosts, which stop on that Error too,
        # are heard leaving first (the clock then names them).
        self.assertEqual(launcher.returncode, 1, err)
        self.assertRegex(err, re.escape(message) + "|vehicles 0-54 left the run")
        env = PlatoonEnv(RING, external=[3, 10], sets=["duration=60", "warmup=1"])
        try:
            for bad in (float("inf"), "1.5", None):
                with self.subTest(bad=bad):
                    env.reset(seed=1)
                    env.step([0.0, 0.0])
                    message = f"the command for vehicle 10 at step 1 is {bad!r} (not a finite number)"
                    with self.assertRaisesRegex(ValueError, "^" + re.escape(message) + "$"):
                        env.step([0.0, bad])
                    self.assertIsNone(env.launcher, "the run is over, its launcher gone")
        finally:
            env.close()

    def test_a_second_controller_for_a_vehicle_is_refused(self):
        launcher, endpoint = launch("py-two", "--external", "3", *self.SHORT)
        at_step_1, refused = threading.Event(), threading.Event()

        def hold_at_step_1(o):
            if o.step == 1:
                at_step_1.set()
                refused.wait(30)  # the run waits here until the second is refused
            return 0.0

        try:
            with platoon_client.connect("py-two", endpoint) as first, \
                    platoon_client.connect("py-two", endpoint) as second:
                ended = []
                driving = threading.Thread(target=lambda: ended.append(first.drive(hold_at_step_1)))
                driving.start()
                try:
                    self.assertTrue(at_step_1.wait(30), "the first drives")
                    # Until the first's token answers queries (Zenoh may
                    # answer one just after a token appears without it).
                    token = "platoon/py-two/alive/controller/3"
                    for _ in range(100):
                        if any(r.ok is not None for r in second.session.liveliness().get(token, timeout=1.0)):
                            break
                    with self.assertRaisesRegex(RuntimeError, "^another controller already drives vehicle 3$"):
                        second.drive(lambda o: 0.0, vehicles=[3])
                finally:
                    refused.set()
                    driving.join(60)
                self.assertEqual(ended, ["stopped"], "the first drives on to the end")
        finally:
            _, err = launcher.communicate(timeout=60)
        self.assertEqual(launcher.returncode, 0, err)

    def test_an_env_in_a_process_forked_after_use_is_refused_and_spawn_works(self):
        from gymnasium.vector import AsyncVectorEnv

        make = functools.partial(PlatoonEnv, RING, external=[3], sets=["duration=5", "warmup=1"])
        used = make()
        try:
            used.reset(seed=1)
        finally:
            used.close()
        forked = AsyncVectorEnv([make], context="fork")
        try:
            forked.reset_async(seed=1)
            with self.assertRaisesRegex(RuntimeError, "context='spawn'"):
                forked.reset_wait(timeout=60)
        finally:
            forked.close(terminate=True)
        spawned = AsyncVectorEnv([make], context="spawn")
        try:
            spawned.reset_async(seed=1)
            observations, _ = spawned.reset_wait(timeout=60)
            self.assertEqual(observations.shape, (1, 1, 9))
        finally:
            spawned.close()


if __name__ == "__main__":
    unittest.main()
