"""The wire layouts of docs/protocol.md: bincode 2, fixed-width little-endian."""

import struct
from typing import NamedTuple


class VehicleState(NamedTuple):
    """A vehicle's state at one step (44 bytes)."""

    id: int
    step: int
    t: float
    x: float
    v: float
    a: float


class Observation(NamedTuple):
    """What an external vehicle's law would receive at one step (106 bytes).

    Absent inputs (no leader or gap behind in this topology) have their
    ``has_`` flag False and zero values.
    """

    id: int
    step: int
    t: float
    x: float
    v: float
    a: float
    gap: float
    predecessor_v: float
    predecessor_a: float
    has_leader: bool
    leader_v: float
    leader_a: float
    leader_distance: float
    leader_places: int
    has_gap_behind: bool
    gap_behind: float


STATE = struct.Struct("<IQdddd")
OBSERVATION = struct.Struct("<IQdddddddBdddIBd")
COMMAND = struct.Struct("<Qd")
TICK = struct.Struct("<Qd")

# Control variants: a u32 index, then the fields.
START, STOP, ERROR, HELLO = range(4)


class MalformedMessage(ValueError):
    """A payload that is not the message its key carries."""


def _unpack(layout: struct.Struct, payload: bytes, what: str):
    if len(payload) != layout.size:
        raise MalformedMessage(f"{what}: {len(payload)} bytes, expected {layout.size}")
    return layout.unpack(payload)


def decode_state(payload: bytes) -> VehicleState:
    return VehicleState(*_unpack(STATE, payload, "a state"))


def decode_observation(payload: bytes) -> Observation:
    fields = list(_unpack(OBSERVATION, payload, "an observation"))
    for flag in (9, 14):
        if fields[flag] not in (0, 1):
            raise MalformedMessage(f"an observation flag is {fields[flag]}, not 0 or 1")
        fields[flag] = bool(fields[flag])
    return Observation(*fields)


def encode_command(step: int, acceleration: float) -> bytes:
    return COMMAND.pack(step, acceleration)


def encode_error(message: str) -> bytes:
    """``Control::Error { message }``."""
    text = message.encode("utf-8")
    return struct.pack("<IQ", ERROR, len(text)) + text


def decode_control(payload: bytes):
    """``("start", steps)``, ``("stop", None)``, ``("error", message)`` or ``("hello", None)``."""
    if len(payload) < 4:
        raise MalformedMessage("a control message shorter than its variant index")
    (variant,) = struct.unpack_from("<I", payload)
    if variant == START and len(payload) == 12:
        return "start", struct.unpack_from("<Q", payload, 4)[0]
    if variant in (STOP, HELLO) and len(payload) == 4:
        return ("stop" if variant == STOP else "hello"), None
    if variant == ERROR and len(payload) >= 12:
        (length,) = struct.unpack_from("<Q", payload, 4)
        if len(payload) == 12 + length:
            return "error", payload[12:].decode("utf-8", errors="replace")
    raise MalformedMessage(f"not a control message ({len(payload)} bytes, variant {variant})")
