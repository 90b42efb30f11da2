"""A Gymnasium environment: one episode is one ``platoon launch`` run whose
external vehicles take the agent's actions (docs/external.md).

Observation: for each external vehicle (rows, in id order) ``v, a, gap,
predecessor_v, predecessor_a, leader_v, leader_a, leader_distance,
gap_behind`` (absent inputs are 0). Action: each vehicle's commanded
acceleration in [-5, 1] m/s² (the update scheme's clamps). The episode is
truncated after the scenario's K steps; ``info["summary"]`` then holds the
run's summary, as ``platoon analyze`` gives it from the recording.

Default reward, per step and averaged over the external vehicles:
``-(predecessor_v - v)**2 - 0.1 * action**2``, and ``-10`` more when the
gap is below 2 m: follow smoothly without closing in. Pass ``reward=f`` with
``f(observations, action, next_observations) -> float`` (lists of
:class:`Observation`) for your own.

``reset(seed=s)`` sets the scenario's ``seed``; an unseeded reset draws one
from ``self.np_random``. An episode ends early with :class:`RunFailed`,
carrying the launcher's words, when the run does (its error, the launcher's
``--step-timeout``, which is ``step_timeout``, or its clock gone), and with
``ValueError`` for an action that is not a finite number, after ending the
run with that error.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from typing import Callable, List, Optional, Sequence

import gymnasium as gym
import numpy as np
import zenoh

from . import _open, GRACE, Run, RunFailed, finite_command, open_session, refuse_after_fork
from .messages import Observation, decode_observation, encode_command

A_MIN, A_MAX = -5.0, 1.0
# How long the launcher has to listen and answer the handshake up to the
# step-0 observation (its own start-up timeout is 60 s and more).
STARTUP = 60.0
FEATURES = (
    "v",
    "a",
    "gap",
    "predecessor_v",
    "predecessor_a",
    "leader_v",
    "leader_a",
    "leader_distance",
    "gap_behind",
)


def default_reward(observations: List[Observation], action: np.ndarray, next_observations: List[Observation]) -> float:
    total = 0.0
    for o, u in zip(next_observations, action):
        total -= (o.predecessor_v - o.v) ** 2 + 0.1 * float(u) ** 2
        if o.gap < 2.0:
            total -= 10.0
    return total / len(next_observations)


def find_platoon() -> str:
    """The ``platoon`` executable: ``$PLATOON``, on the PATH, or a release
    build of the repository the client sits in."""
    if os.environ.get("PLATOON"):
        return os.environ["PLATOON"]
    found = shutil.which("platoon")
    if found:
        return found
    here = os.path.dirname(os.path.abspath(__file__))
    for up in (os.path.join(here, "..", "..", ".."), os.getcwd()):
        candidate = os.path.normpath(os.path.join(up, "target", "release", "platoon"))
        if os.path.exists(candidate):
            return candidate
    raise FileNotFoundError("no platoon executable: build it (cargo build --release) or set $PLATOON")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PlatoonEnv(gym.Env):
    """External vehicles of a launched run as an environment."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        launch_file: str,
        external: Sequence[int] = (0,),
        sets: Sequence[str] = (),
        reward: Optional[Callable] = None,
        record: Optional[str] = None,
        keep_recording: bool = False,
        hosting: str = "tasks",
        platoon: Optional[str] = None,
        step_timeout: float = 30.0,
    ):
        self.launch_file = launch_file
        self.ids = sorted(int(i) for i in external)
        self.sets = list(sets)
        self.reward_function = reward or default_reward
        self.record = record
        self.keep_recording = keep_recording
        self.hosting = hosting
        self.platoon = platoon or find_platoon()
        self.step_timeout = step_timeout
        n = len(self.ids)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n, len(FEATURES)), dtype=np.float64)
        self.action_space = gym.spaces.Box(A_MIN, A_MAX, shape=(n,), dtype=np.float64)
        # The episode's `platoon launch` process, while it runs.
        self.launcher: Optional[subprocess.Popen] = None
        self._run: Optional[Run] = None
        self._stdout = self._stderr = None
        self._owner = os.getpid()
        self._workdir = tempfile.mkdtemp(prefix="platoon-env-")
        self._episode = 0
        self.recording: Optional[str] = None
        self.summary: Optional[dict] = None

    # The run -------------------------------------------------------------

    def _start(self, seed: int) -> None:
        self._episode += 1
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        run_id = f"gym-{os.getpid()}-{self._episode}"
        # Kept recordings go where `platoon launch` puts them by default.
        folder = os.path.join("results", "recordings") if self.keep_recording else self._workdir
        self.recording = self.record or os.path.join(folder, f"{run_id}.mcap")
        command = [
            self.platoon, "launch", self.launch_file, "--json", "--run", run_id,
            "--listen", endpoint, "--hosting", self.hosting, "--record", self.recording,
            "--external", ",".join(map(str, self.ids)), "--step-timeout", repr(float(self.step_timeout)),
        ]
        for assignment in self.sets + [f"seed={seed}"]:
            command += ["--set", assignment]
        self._stdout = open(os.path.join(self._workdir, f"{run_id}.json"), "w+")
        self._stderr = open(os.path.join(self._workdir, f"{run_id}.log"), "w+")
        self.launcher = subprocess.Popen(command, stdout=self._stdout, stderr=self._stderr)
        _open.add(self)  # closed, with its launcher, at the interpreter's exit
        self._run = run = self._join(run_id, endpoint)
        self.steps = run.steps
        run._refuse_a_second_controller(self.ids)
        self._inbox = {i: {} for i in self.ids}
        self._publishers, self._subscribers = {}, []
        for vehicle in self.ids:
            self._publishers[vehicle] = run.session.declare_publisher(
                run._key("vehicle", vehicle, "command"), congestion_control=zenoh.CongestionControl.BLOCK
            )

            def on_observation(sample, vehicle=vehicle):
                try:
                    o = decode_observation(sample.payload.to_bytes())
                except ValueError:
                    return
                with run._changed:
                    self._inbox[vehicle][o.step] = o
                    run._observe(o.step)
                    run._changed.notify_all()

            self._subscribers.append(
                run.session.declare_subscriber(run._key("vehicle", vehicle, "observation"), on_observation)
            )
        for vehicle in self.ids:
            run.announce(f"controller/{vehicle}")

    def _join(self, run_id: str, endpoint: str) -> Run:
        """The episode's run once its launcher listens, or the launcher's own
        error as soon as it exits (a bad scenario key: exit 2)."""
        deadline = time.monotonic() + STARTUP
        while True:
            if self.launcher.poll() is not None:
                raise RunFailed(self._launcher_ended())
            try:
                return Run(run_id, open_session(endpoint, patience=0), patience=STARTUP)
            except ConnectionError:
                if time.monotonic() > deadline:
                    raise RunFailed(f"platoon launch did not serve run {run_id} on {endpoint} within {STARTUP} s: {self._log()}") from None
            time.sleep(0.05)  # while the launcher starts

    def _log(self) -> str:
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read()[-2000:].strip()

    def _launcher_ended(self) -> str:
        code = self.launcher.wait()
        how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        return f"platoon launch {how}: {self._log()}"

    def _observations(self, step: int, timeout: float) -> List[Observation]:
        """Every external vehicle's observation of ``step``, as they come;
        the episode ends with :class:`RunFailed` if the run does first."""
        run, inbox = self._run, self._inbox

        def arrived():
            return all(step in inbox[i] for i in self.ids)

        if not run._wait_for(arrived, timeout) and run._end == ("stop", None):
            # Stop can overtake the last observations, which come from the
            # hosts (docs/protocol.md section 5).
            with run._changed:
                run._changed.wait_for(arrived, GRACE)
        with run._changed:
            if arrived():
                observations = [inbox[i].pop(step) for i in self.ids]
                for i in self.ids:
                    for old in [s for s in inbox[i] if s < step]:
                        del inbox[i][old]
                return observations
        end = run._end
        if end is None:
            why = f"no observation of step {step} within {timeout} s"
        elif end[0] == "error":
            why = end[1]
        else:
            why = f"the run stopped before the observation of step {step}"
        self._stop()
        raise RunFailed(why)

    @staticmethod
    def _array(observations: List[Observation]) -> np.ndarray:
        return np.array([[getattr(o, f) for f in FEATURES] for o in observations], dtype=np.float64)

    def _stop(self) -> None:
        """Ends the episode: closes its session, interrupts its launcher if
        the run is still going (SIGINT: it closes the recording), waits for
        it and reads the summary. Safe at any point of ``_start``, and
        again."""
        # A run that ended (Stop, Error, its clock gone) ends its launcher.
        ended = self._run is not None and self._run._end is not None
        if self._run is not None:
            self._run.close()
            self._run = None
        if self.launcher is not None:
            if not ended and self.launcher.poll() is None:
                self.launcher.send_signal(signal.SIGINT)
            try:
                self.launcher.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.launcher.kill()
                self.launcher.wait()
            self.launcher = None
        if self._stdout is not None:
            self._stdout.seek(0)
            text = self._stdout.read().strip()
            self.summary = json.loads(text) if text else None
            self._stdout.close()
            self._stderr.close()
            self._stdout = self._stderr = None
        _open.discard(self)

    # Gymnasium ------------------------------------------------------------

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        refuse_after_fork()  # before anything of the parent's is touched
        super().reset(seed=seed)
        self._stop()
        self._discard()
        self.summary = None
        if seed is None:
            # Gymnasium's convention: unseeded episodes draw from np_random,
            # so they differ, and an env seeded once replays its sequence.
            seed = int(self.np_random.integers(2**32))
        self._start(seed)
        self._step = 0
        self._last = self._observations(0, STARTUP)
        return self._array(self._last), {"step": 0, "seed": self._run.roster["scenario"]["seed"]}

    def step(self, action):
        if self._run is None:
            raise RuntimeError("step() before reset() or after the episode ended")
        values = np.asarray(action, dtype=object).reshape(len(self.ids))
        try:
            action = np.array([finite_command(v, self._step, u) for v, u in zip(self.ids, values)])
        except ValueError as error:
            self._run.abort(str(error))
            self._stop()
            raise
        for vehicle, u in zip(self.ids, action):
            self._publishers[vehicle].put(encode_command(self._step, float(u)))
        self._step += 1
        # A guard: the launcher's --step-timeout fails a stuck step first,
        # with its own message.
        observations = self._observations(self._step, self.step_timeout + 10.0)
        reward = float(self.reward_function(self._last, action, observations))
        self._last = observations
        truncated = self._step >= self.steps
        info = {"step": self._step}
        if truncated:
            self._run.wait(self.step_timeout)
            self._stop()
            info["summary"] = self.summary
            info["recording"] = self.recording
        return self._array(observations), reward, False, truncated, info

    def _discard(self) -> None:
        if self.recording and not self.keep_recording and not self.record and os.path.exists(self.recording):
            os.remove(self.recording)

    def close(self):
        """Ends the episode still going and removes what the environment
        wrote but was not asked to keep. Idempotent; in a copy made by
        fork() it leaves the parent's launcher and session alone."""
        if os.getpid() != self._owner:
            return
        self._stop()
        self._discard()
        shutil.rmtree(self._workdir, ignore_errors=True)
