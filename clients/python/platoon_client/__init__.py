"""A client of platoon runs on Zenoh (docs/protocol.md, docs/external.md).

>>> run = platoon_client.connect("demo", "tcp/127.0.0.1:7447")
>>> run.roster["vehicles"][3]["role"]
'PV'
>>> run.drive({3: lambda o: 0.1 * (o.gap - 0.6 * o.v - 2.0)})
'stopped'
"""

import json
import queue
import threading
import time
from typing import Callable, Dict, Iterable, Iterator, Optional, Tuple, Union

import numpy as np
import zenoh

from .messages import (
    Observation,
    VehicleState,
    decode_control,
    decode_observation,
    decode_state,
    encode_command,
)

__all__ = [
    "connect",
    "Run",
    "RunFailed",
    "Observation",
    "VehicleState",
]


class RunFailed(RuntimeError):
    """The run ended with an error (the clock's or a host's message)."""


def _config(endpoint: Optional[str], config_file: Optional[str]) -> "zenoh.Config":
    if config_file is None:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
    else:
        # A secured run's role (launch/secure/observer.json5): its TLS
        # certificates, user and password, and perhaps its endpoint.
        config = zenoh.Config.from_file(config_file)
    config.insert_json5("mode", '"client"')
    if endpoint is not None:
        # In place of the file's: a client needs one way in.
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return config


def open_session(
    endpoint: Optional[str], patience: float = 30.0, config_file: Optional[str] = None
) -> "zenoh.Session":
    """A client session to ``endpoint`` (or the one ``config_file`` names),
    retried while the run starts up."""
    deadline = time.monotonic() + patience
    while True:
        try:
            return zenoh.open(_config(endpoint, config_file))
        except zenoh.ZError as error:
            if time.monotonic() > deadline:
                where = endpoint or f"the endpoints of {config_file}"
                raise ConnectionError(f"cannot connect to {where}: {error}") from error
            time.sleep(0.05)


def connect(
    run: str, endpoint: Optional[str] = None, patience: float = 30.0, config_file: Optional[str] = None
) -> "Run":
    """Joins run ``run`` through the launcher's ``--listen`` endpoint, with
    the Zenoh configuration ``config_file`` if given (a secured run)."""
    return Run(run, open_session(endpoint, patience, config_file), patience)


class Follow:
    """The run's clock: every tick and control message it publishes carries
    its Zenoh id as an attachment (docs/protocol.md). Follow the clock of
    the first Hello or tick heard and ignore any other; before that, take a
    Stop or an Error from anyone."""

    def __init__(self):
        self.clock: Optional[bytes] = None

    def admits(self, binds: bool, sample) -> bool:
        attachment = sample.attachment
        sender = attachment.to_bytes() if attachment is not None else None
        if self.clock is not None:
            return sender == self.clock
        if binds and sender is not None and len(sender) == 16:
            self.clock = sender
            return True
        return not binds


class Run:
    """One run on the bus: its roster, its states, its external vehicles."""

    def __init__(self, run: str, session: "zenoh.Session", patience: float = 30.0):
        self.run = run
        self.session = session
        self.roster = self._fetch_roster(patience)
        self.vehicles = len(self.roster["vehicles"])
        self.steps = self.roster["steps"]
        self._tokens = []
        self._ended = threading.Event()
        self._end: Optional[Tuple[str, Optional[str]]] = None
        self._follow = Follow()
        self._control = session.declare_subscriber(self._key("control"), self._on_control)

    def _key(self, *parts) -> str:
        return "/".join(("platoon", self.run) + tuple(str(p) for p in parts))

    def _fetch_roster(self, patience: float) -> dict:
        deadline = time.monotonic() + patience
        while time.monotonic() < deadline:
            for reply in self.session.get(self._key("roster", "json"), timeout=0.5):
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_bytes())
            time.sleep(0.1)
        raise ConnectionError(f"no clock serves run {self.run} within {patience} s")

    def _on_control(self, sample) -> None:
        try:
            kind, value = decode_control(sample.payload.to_bytes())
        except ValueError:
            return
        if not self._follow.admits(kind == "hello", sample):
            return
        if kind in ("stop", "error") and self._end is None:
            self._end = (kind, value)
            self._ended.set()

    def announce(self, node: str):
        """Declares the liveliness token ``alive/<node>`` (``observer/me``):
        the clock's ``--observers N`` waits for observer tokens, and names a
        node whose token vanishes mid-run."""
        token = self.session.liveliness().declare_token(self._key("alive", node))
        self._tokens.append(token)
        return token

    def states(self, callback: Callable[[VehicleState], None]):
        """Calls ``callback`` with every vehicle state as it arrives; keep the
        returned subscriber alive. Malformed payloads are skipped."""

        def on_sample(sample):
            try:
                state = decode_state(sample.payload.to_bytes())
            except ValueError:
                return
            callback(state)

        return self.session.declare_subscriber(self._key("vehicle", "*", "state"), on_sample)

    def steps_as_arrays(self, timeout: float = 30.0) -> Iterator[Tuple[int, np.ndarray]]:
        """Yields ``(k, states)`` for each complete step, ``states`` an
        ``N x 3`` array of ``x, v, a`` by vehicle id, until the run ends.
        Join before the start (an observer token and ``--observers 1``) to
        see every step from 0."""
        n = self.vehicles
        pending: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}
        complete: "queue.Queue[Tuple[int, np.ndarray]]" = queue.Queue()
        lock = threading.Lock()

        def on_state(s: VehicleState):
            if s.id >= n:
                return
            with lock:
                values, seen = pending.setdefault(s.step, (np.zeros((n, 3)), np.zeros(n, bool)))
                values[s.id] = (s.x, s.v, s.a)
                seen[s.id] = True
                if seen.all():
                    del pending[s.step]
                    complete.put((s.step, values))

        subscriber = self.states(on_state)
        try:
            while True:
                try:
                    yield complete.get(timeout=0.05)
                except queue.Empty:
                    if self._ended.is_set() and complete.empty():
                        return
                    timeout -= 0.05
                    if timeout < 0:
                        raise TimeoutError("no complete step within the timeout")
        finally:
            subscriber.undeclare()

    def drive(
        self,
        controllers: Union[Dict[int, Callable[[Observation], float]], Callable[[Observation], float]],
        vehicles: Optional[Iterable[int]] = None,
    ) -> str:
        """Drives external vehicles until the run ends: each observation goes
        to its vehicle's function, whose return value (m/s², before
        clamping) is the command. ``controllers`` is ``{id: function}``, or
        one function for ``vehicles`` (every external vehicle by default).
        Returns ``"stopped"``; raises :class:`RunFailed` when the run fails."""
        if callable(controllers):
            ids = list(vehicles) if vehicles is not None else self.external()
            controllers = {i: controllers for i in ids}
        failures = []
        publishers = {}
        subscribers = []
        for vehicle, control in controllers.items():
            publisher = self.session.declare_publisher(
                self._key("vehicle", vehicle, "command"),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            publishers[vehicle] = publisher

            def answer(sample, control=control, publisher=publisher):
                try:
                    observation = decode_observation(sample.payload.to_bytes())
                    acceleration = float(control(observation))
                except Exception as error:  # the controller's bug ends its run
                    failures.append(error)
                    self._ended.set()
                    return
                publisher.put(encode_command(observation.step, acceleration))

            subscribers.append(
                self.session.declare_subscriber(self._key("vehicle", vehicle, "observation"), answer)
            )
            self.announce(f"controller/{vehicle}")
        self._ended.wait()
        for subscriber in subscribers:
            subscriber.undeclare()
        if failures:
            raise failures[0]
        kind, message = self._end
        if kind == "error":
            raise RunFailed(message)
        return "stopped"

    def external(self) -> list:
        """The ids of the run's external vehicles."""
        return [v["id"] for v in self.roster["vehicles"] if v["external"]]

    def wait(self, timeout: Optional[float] = None) -> Optional[Tuple[str, Optional[str]]]:
        """Waits for the end: ``("stop", None)`` or ``("error", message)``."""
        self._ended.wait(timeout)
        return self._end

    def close(self) -> None:
        for token in self._tokens:
            token.undeclare()
        self._tokens.clear()
        self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()
