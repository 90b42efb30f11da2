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
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from typing import Callable, List, Optional, Sequence

import gymnasium as gym
import numpy as np

from . import Run, RunFailed, open_session
from .messages import Observation, decode_observation, encode_command

A_MIN, A_MAX = -5.0, 1.0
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
        self._process: Optional[subprocess.Popen] = None
        self._run: Optional[Run] = None
        self._workdir = tempfile.mkdtemp(prefix="platoon-env-")
        self._episode = 0
        self.recording: Optional[str] = None
        self.summary: Optional[dict] = None

    # The run -------------------------------------------------------------

    def _start(self, seed: Optional[int]) -> None:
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
            "--external", ",".join(map(str, self.ids)),
        ]
        for assignment in self.sets + ([f"seed={seed}"] if seed is not None else []):
            command += ["--set", assignment]
        self._stdout = open(os.path.join(self._workdir, f"{run_id}.json"), "w+")
        self._stderr = open(os.path.join(self._workdir, f"{run_id}.log"), "w+")
        self._process = subprocess.Popen(command, stdout=self._stdout, stderr=self._stderr)
        try:
            self._run = Run(run_id, open_session(endpoint), patience=30.0)
        except ConnectionError:
            raise RuntimeError(f"the run did not start: {self._log()}")
        self.steps = self._run.steps
        self._inbox = {i: {} for i in self.ids}
        self._arrived = threading.Condition()
        run = self._run
        self._publishers = {}
        self._subscribers = []
        for vehicle in self.ids:
            self._publishers[vehicle] = run.session.declare_publisher(run._key("vehicle", vehicle, "command"))

            def on_observation(sample, vehicle=vehicle):
                try:
                    o = decode_observation(sample.payload.to_bytes())
                except ValueError:
                    return
                with self._arrived:
                    self._inbox[vehicle][o.step] = o
                    self._arrived.notify_all()

            self._subscribers.append(run.session.declare_subscriber(run._key("vehicle", vehicle, "observation"), on_observation))
            run.announce(f"controller/{vehicle}")

    def _log(self) -> str:
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read()[-2000:]

    def _observations(self, step: int) -> List[Observation]:
        """Every external vehicle's observation of ``step``, as they come."""
        deadline = time.monotonic() + self.step_timeout
        with self._arrived:
            while not all(step in self._inbox[i] for i in self.ids):
                end = self._run._end
                if end is not None and end[0] == "error":
                    raise RunFailed(end[1])
                if time.monotonic() > deadline or self._process.poll() is not None:
                    raise RunFailed(f"no observation of step {step}: {self._log()}")
                self._arrived.wait(0.05)
            observations = [self._inbox[i].pop(step) for i in self.ids]
            for i in self.ids:
                for old in [s for s in self._inbox[i] if s < step]:
                    del self._inbox[i][old]
        return observations

    @staticmethod
    def _array(observations: List[Observation]) -> np.ndarray:
        return np.array([[getattr(o, f) for f in FEATURES] for o in observations], dtype=np.float64)

    def _stop(self) -> None:
        """Ends a run still going (the recording is closed) and reads its summary."""
        if self._process is None:
            return
        if self._process.poll() is None:
            self._process.send_signal(signal.SIGINT)
        try:
            self._process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self._stdout.seek(0)
        text = self._stdout.read().strip()
        self.summary = json.loads(text) if text else None
        self._stdout.close()
        self._stderr.close()
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._run.close()
        self._process = None
        self._run = None

    # Gymnasium ------------------------------------------------------------

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self._stop()
        self._discard()
        self.summary = None
        self._start(seed)
        self._step = 0
        self._last = self._observations(0)
        return self._array(self._last), {"step": 0}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(len(self.ids))
        if self._run is None:
            raise RuntimeError("step() before reset() or after the episode ended")
        for vehicle, u in zip(self.ids, action):
            self._publishers[vehicle].put(encode_command(self._step, float(u)))
        self._step += 1
        observations = self._observations(self._step)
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
        self._stop()
        self._discard()
        shutil.rmtree(self._workdir, ignore_errors=True)
