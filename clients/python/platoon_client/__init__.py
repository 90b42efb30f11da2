"""A client of platoon runs on Zenoh (docs/protocol.md, docs/external.md).

>>> run = platoon_client.connect("demo", "tcp/127.0.0.1:7447")
>>> run.roster["vehicles"][3]["role"]
'PV'
>>> run.drive({3: lambda o: 0.1 * (o.gap - 0.6 * o.v - 2.0)})
'stopped'

A run ends at Stop or Error, or when its clock's liveliness token goes (the
rule of nodes/src/lifecycle.rs). Runs and environments left open are closed
at the interpreter's exit, and a process forked after Zenoh was used refuses
to open sessions (docs/external.md, "The run's end").
"""

import json
import math
import os
import re
import threading
import time
import weakref
from collections import deque
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Tuple, Union

import numpy as np
import zenoh

from .messages import (
    Observation,
    VehicleState,
    decode_control,
    decode_observation,
    decode_state,
    encode_command,
    encode_error,
)

__all__ = [
    "connect",
    "Run",
    "RunFailed",
    "Observation",
    "VehicleState",
    "finite_command",
]

# How long, from the first news of the end, to wait for what is still due:
# Zenoh can deliver the clock token's end ahead of the last Stop and
# observations, and Stop ahead of the last observations (GRACE of
# nodes/src/lifecycle.rs, the rule of every node of the run).
GRACE = 2.0


class RunFailed(RuntimeError):
    """The run ended with an error (the clock's or a host's message), or its
    clock left it before the last step."""


# Sessions at the interpreter's exit and across fork() ----------------------

# What is still open (runs, environments), to close at the exit: Zenoh's
# threads are not daemons, and the interpreter waits for them before the
# atexit module's hooks run; threading's own exit hooks run before that wait.
_open: "weakref.WeakSet" = weakref.WeakSet()


def _close_at_exit() -> None:
    for thing in list(_open):
        thing.close()


threading._register_atexit(_close_at_exit)

# Whether this process started Zenoh's runtime, and whether it is a fork() of
# a process that had: Zenoh's threads stay in the parent, and without them
# opening, closing or even dropping a session in the child hangs.
_zenoh_started = False
_forked_after_zenoh = False
# A forked child's copies of the parent's runs and environments, kept so
# that none is ever dropped there.
_inherited: list = []


def _after_fork_in_child() -> None:
    global _forked_after_zenoh
    _forked_after_zenoh = _zenoh_started
    _inherited.extend(_open)
    _open.clear()


os.register_at_fork(after_in_child=_after_fork_in_child)


def refuse_after_fork() -> None:
    """Raises if this process cannot open a Zenoh session: it is a fork() of
    one that had opened one."""
    if _forked_after_zenoh:
        raise RuntimeError(
            "this process was forked from one that had opened a Zenoh session, whose threads "
            "it did not inherit: a session opened here would hang. Start it with "
            "multiprocessing's 'spawn' or 'forkserver' instead of 'fork' (gymnasium: "
            "AsyncVectorEnv(env_fns, context='spawn'))"
        )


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
    retried while the run starts up (``patience=0``: tried once)."""
    global _zenoh_started
    refuse_after_fork()
    _zenoh_started = True  # Zenoh's runtime starts with the first attempt
    deadline = time.monotonic() + patience
    while True:
        try:
            return zenoh.open(_config(endpoint, config_file))
        except zenoh.ZError as error:
            if time.monotonic() >= deadline:
                where = endpoint or f"the endpoints of {config_file}"
                raise ConnectionError(f"cannot connect to {where}: {error}") from error
            time.sleep(0.05)


def connect(
    run: str, endpoint: Optional[str] = None, patience: float = 30.0, config_file: Optional[str] = None
) -> "Run":
    """Joins run ``run`` through the launcher's ``--listen`` endpoint, with
    the Zenoh configuration ``config_file`` if given (a secured run)."""
    return Run(run, open_session(endpoint, patience, config_file), patience)


def finite_command(vehicle: int, step: int, value) -> float:
    """``value`` as the command of ``vehicle`` at ``step``. The host refuses
    NaN and ±inf (docs/protocol.md section 6), and what is not a number
    cannot be sent: both are refused here, before anything is published."""
    number = None
    if not isinstance(value, (str, bytes)):  # float("1.5") would parse
        try:
            number = float(value)
        except (TypeError, ValueError):
            pass
    if number is None or not math.isfinite(number):
        raise ValueError(f"the command for vehicle {vehicle} at step {step} is {value!r} (not a finite number)")
    return number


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
    """One run on the bus: its roster, its states, its external vehicles.

    It follows the run's end: Stop or Error on ``control``, or the clock's
    liveliness token leaving (the launcher died or was killed). It takes
    ``session`` over: closing the run, or failing to join it, closes it."""

    def __init__(self, run: str, session: "zenoh.Session", patience: float = 30.0):
        self.run = run
        self.session = session
        self._pid = os.getpid()
        self._closed = False
        self._tokens = []
        # Notified on every change a wait may be for: the end, the clock's
        # departure, an observation, a complete step, a controller's failure.
        self._changed = threading.Condition()
        self._end: Optional[Tuple[str, Optional[str]]] = None
        self._clock_left: Optional[float] = None  # when (time.monotonic())
        self._observed: Optional[int] = None  # the highest step observed
        self._follow = Follow()
        _open.add(self)
        try:
            # Remote only: an Error this client publishes (abort) ends its
            # run when the clock sends it back, not at once.
            self._control = session.declare_subscriber(
                self._key("control"), self._on_control, allowed_origin=zenoh.Locality.REMOTE
            )
            # Watched before the roster is asked for: the clock's answer then
            # proves it was there once the watch began. With history: a
            # session that was never told of a token is not told that it
            # went either when the link to its holder breaks (a killed
            # launcher), only when it is undeclared.
            self._clock = session.liveliness().declare_subscriber(
                self._key("alive", "clock"), self._on_clock, history=True
            )
            self.roster = self._fetch_roster(patience)
        except BaseException:
            self.close()
            raise
        self.vehicles = len(self.roster["vehicles"])
        self.steps = self.roster["steps"]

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
        if self._follow.admits(kind == "hello", sample) and kind in ("stop", "error"):
            self._finish(kind, value)

    def _on_clock(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            with self._changed:
                if self._clock_left is None:
                    self._clock_left = time.monotonic()
                self._changed.notify_all()

    def _finish(self, kind: str, value: Optional[str]) -> None:
        """The first end counts (a Stop after an Error, an Error after the
        clock's departure decided the end...)."""
        with self._changed:
            if self._end is None:
                self._end = (kind, value)
            self._changed.notify_all()

    def _observe(self, step: int) -> None:
        """Notes the observation (or complete state) of ``step``; the caller
        holds the lock of ``_changed``. Only the last step can change how a
        wait ends (a clock gone after it ended a complete run): a wake-up
        per step would cost the lockstep's round trip."""
        self._observed = step if self._observed is None else max(self._observed, step)
        if step >= self.steps:
            self._changed.notify_all()

    def _wait_for(self, done: Callable[[], bool], timeout: Optional[float] = None) -> bool:
        """Waits, at most ``timeout`` s, until ``done()`` (called under the
        lock of ``_changed``) or the run's end; returns ``done()``.

        Stop and Error end the run at once. After the clock's token left,
        if neither comes within GRACE, the run was complete when its last
        step was observed, and aborted otherwise (nodes/src/lifecycle.rs):
        one's own last step says nothing of the others', which the clock
        may still fail on."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._changed:
            while not done() and self._end is None:
                now = time.monotonic()
                if self._clock_left is not None and now >= self._clock_left + GRACE:
                    step = self._observed
                    if step is not None and step >= self.steps:
                        self._finish("stop", None)
                    else:
                        where = "" if step is None else f" at step {step}"
                        self._finish("error", f"the clock left the run{where}")
                    break
                if deadline is not None and now >= deadline:
                    break
                grace = None if self._clock_left is None else self._clock_left + GRACE
                wake = min((w for w in (deadline, grace) if w is not None), default=None)
                self._changed.wait(None if wake is None else wake - now)
            return done()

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
        see every step from 0. Raises ``TimeoutError`` when no step
        completes within ``timeout`` s."""
        n = self.vehicles
        pending: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}
        complete: "deque[Tuple[int, np.ndarray]]" = deque()

        def on_state(s: VehicleState):
            if s.id >= n:
                return
            with self._changed:
                values, seen = pending.setdefault(s.step, (np.zeros((n, 3)), np.zeros(n, bool)))
                values[s.id] = (s.x, s.v, s.a)
                seen[s.id] = True
                if seen.all():
                    del pending[s.step]
                    complete.append((s.step, values))
                    self._observe(s.step)
                    self._changed.notify_all()

        subscriber = self.states(on_state)
        try:
            while True:
                if not self._wait_for(lambda: bool(complete), timeout):
                    if self._end is not None:
                        return
                    raise TimeoutError(f"no complete step within {timeout} s")
                with self._changed:
                    step = complete.popleft()
                yield step
        finally:
            subscriber.undeclare()

    def drive(
        self,
        controllers: Union[Dict[int, Callable[[Observation], float]], Callable[[Observation], float]],
        vehicles: Optional[Iterable[int]] = None,
    ) -> str:
        """Drives external vehicles until the run ends: each observation goes
        to its vehicle's function, whose return value (m/s², before
        clamping, a finite number) is the command. ``controllers`` is
        ``{id: function}``, or one function for ``vehicles`` (every external
        vehicle by default). Returns ``"stopped"``; raises :class:`RunFailed`
        when the run fails or its clock leaves it, and what the function
        raised (or ``ValueError`` for a command that is not a finite number)
        once it has ended the run with that error."""
        if callable(controllers):
            ids = list(vehicles) if vehicles is not None else self.external()
            controllers = {i: controllers for i in ids}
        self._refuse_a_second_controller(controllers)
        failures: List[Tuple[str, BaseException]] = []

        def fail(message: str, error: BaseException) -> None:
            """The controller's own failure ends the run for it at once,
            unless the clock's word came first (docs/protocol.md section 5)."""
            with self._changed:
                if self._end is None:
                    failures.append((message, error))
                self._changed.notify_all()

        subscribers, tokens = [], []
        try:
            for vehicle, control in controllers.items():
                publisher = self.session.declare_publisher(
                    self._key("vehicle", vehicle, "command"),
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )

                def answer(sample, vehicle=vehicle, control=control, publisher=publisher):
                    try:
                        observation = decode_observation(sample.payload.to_bytes())
                    except ValueError:
                        return  # as every node does with a malformed payload
                    with self._changed:
                        self._observe(observation.step)
                    if failures:
                        return
                    try:
                        value = control(observation)
                    except Exception as error:  # the controller's bug ends its run
                        return fail(f"the controller of vehicle {vehicle} failed at step {observation.step}: {error!r}", error)
                    try:
                        acceleration = finite_command(vehicle, observation.step, value)
                    except ValueError as error:
                        return fail(str(error), error)
                    try:
                        publisher.put(encode_command(observation.step, acceleration))
                    except zenoh.ZError as error:  # the session closed: the run is over here
                        message = f"publishing a command failed: {error}"
                        fail(message, RunFailed(message))

                subscribers.append(
                    self.session.declare_subscriber(self._key("vehicle", vehicle, "observation"), answer)
                )
            # Last, as the protocol asks: the clock names a controller that
            # dies once it holds this token.
            tokens = [self.announce(f"controller/{vehicle}") for vehicle in controllers]
            self._wait_for(lambda: bool(failures))
            if failures:
                message, error = failures[0]
                self.abort(message)
                raise error
        finally:
            for subscriber in subscribers:
                subscriber.undeclare()
            for token in tokens:
                token.undeclare()
                self._tokens.remove(token)
        kind, message = self._end
        if kind == "error":
            # The host's word for two controllers answering one observation.
            second = re.match(r"a second command for vehicle (\d+)", message)
            if second and int(second.group(1)) in controllers:
                message += f": another controller already drives vehicle {second.group(1)}"
            raise RunFailed(message)
        return "stopped"

    def _refuse_a_second_controller(self, vehicles: Iterable[int]) -> None:
        """Raises if a controller's token ``alive/controller/<id>`` is live
        for one of ``vehicles``: two controllers would send two commands a
        step, which fails the run."""
        driven = set()
        for reply in self.session.liveliness().get(self._key("alive", "controller", "*"), timeout=1.0):
            if reply.ok is not None:
                driven.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        for vehicle in vehicles:
            if str(vehicle) in driven:
                raise RuntimeError(f"another controller already drives vehicle {vehicle}")

    def abort(self, message: str, patience: float = 1.0) -> None:
        """Ends the run with ``message``: an Error on ``control`` that
        carries the identity of the clock this client follows (the clock acts
        only on those, docs/protocol.md section 3). Waits, at most
        ``patience`` s, for the clock to send it back, so that leaving the run
        then cannot overtake it. Before a Hello was heard the identity is
        unknown: then only leaving the run (the tokens' end) tells the clock."""
        clock = self._follow.clock
        if clock is None or self._end is not None or self._closed:
            return
        try:
            self.session.put(
                self._key("control"),
                encode_error(message),
                attachment=clock,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except zenoh.ZError:
            return  # the session closed: leaving is all that is left
        self.wait(patience)

    def external(self) -> list:
        """The ids of the run's external vehicles."""
        return [v["id"] for v in self.roster["vehicles"] if v["external"]]

    def wait(self, timeout: Optional[float] = None) -> Optional[Tuple[str, Optional[str]]]:
        """Waits for the end: ``("stop", None)`` or ``("error", message)``
        (also ``"the clock left the run at step k"``); ``None`` after
        ``timeout`` s without one."""
        self._wait_for(lambda: False, timeout)
        return self._end

    def close(self) -> None:
        """Leaves the run: closes the session, which takes its tokens and
        subscriptions with it. Idempotent. In a copy made by fork() the
        session is the parent's: this leaves it alone."""
        if self._closed:
            return
        self._closed = True
        _open.discard(self)
        self._finish("error", "the connection to the run was closed")
        if self._pid == os.getpid():
            self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()
