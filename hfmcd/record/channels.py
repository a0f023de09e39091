"""The channels of an hfmcd record and their JSON schemas (DESIGN.md section 8).

Every channel has message encoding ``json`` and a schema of encoding ``jsonschema``
(draft 2020-12), the pair Foxglove reads. `/can/*` and `/tick` are exact schemas; the
schemas of `/state`, `/command`, `/safety`, `/params` and `/loop` are open objects with
their expected properties documented, because the core's output shapes are still being
settled (the lead tightens them).

A CAN frame on `/can/rx` or `/can/tx` is handed to the recorder as a dict with
``arbitration_id`` and ``data`` (bytes) and optionally ``dlc``, ``is_error``, ``status``
(an :class:`~hfmcd.types.RxStatus`, its value or its name; `/can/rx` only),
``is_extended_id``, ``is_remote``, ``is_fd``, ``bitrate_switch``,
``error_state_indicator``, ``channel``; or, cheaper to build and to pickle in the loop,
as a tuple ``(arbitration_id, data)`` or ``(arbitration_id, data, status)`` of a classic
11-bit data frame. :func:`can_frame_object` turns either into the JSON object (data as
lowercase hex, the receive status by name).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hfmcd.record.codec import TICK_INPUT_CODEC
from hfmcd.types import RxStatus

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

CAN_RX = "/can/rx"
CAN_TX = "/can/tx"
TICK = "/tick"
STATE = "/state"
COMMAND = "/command"
SAFETY = "/safety"
PARAMS = "/params"
LOOP = "/loop"


@dataclass(frozen=True)
class ChannelSpec:
    """One channel of a record: MCAP topic, schema name, JSON schema, what it holds."""

    topic: str
    schema_name: str
    json_schema: dict[str, Any]
    description: str

    def schema_bytes(self) -> bytes:
        """The schema as written into the MCAP Schema record."""
        return json.dumps(self.json_schema, sort_keys=True, separators=(",", ":")).encode()


_NUMBER = {"type": "number"}
_BOOL = {"type": "boolean"}

CAN_FRAME_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "hfmcd.CanFrame",
    "description": "One CAN frame as it was on the bus; log time is its receive/send time.",
    "type": "object",
    "properties": {
        "t_ns": {"type": "integer", "description": "receive or send time, monotonic ns (= MCAP log time)"},
        "arbitration_id": {"type": "integer", "minimum": 0, "maximum": 0x1FFFFFFF},
        "data": {"type": "string", "pattern": "^([0-9a-f]{2})*$", "description": "payload, lowercase hex"},
        "dlc": {"type": "integer", "minimum": 0, "maximum": 64, "description": "data length code (bytes for CAN FD)"},
        "is_error": {"type": "boolean", "description": "an error frame"},
        "is_extended_id": {"type": "boolean"},
        "is_remote": {"type": "boolean"},
        "is_fd": {"type": "boolean"},
        "bitrate_switch": {"type": "boolean"},
        "error_state_indicator": {"type": "boolean"},
        "channel": {"type": ["string", "integer"], "description": "bus channel name, e.g. can0"},
        "status": {
            "type": "string",
            "enum": [s.name for s in RxStatus],
            "description": "E2E receive status of the frame (/can/rx only); only OK delivers a sample",
        },
    },
    "required": ["t_ns", "arbitration_id", "data", "dlc", "is_error", "is_extended_id", "is_remote", "is_fd"],
    "additionalProperties": False,
}


def _tick_schema() -> dict[str, Any]:
    schema = TICK_INPUT_CODEC.json_schema()
    schema = {"$schema": JSON_SCHEMA_DIALECT, **schema, "title": "hfmcd.TickInput"}
    schema["description"] = (
        "Everything the pure core saw in one control period (hfmcd.types.TickInput); "
        "replay feeds it back bit for bit. Per-node arrays are indexed by NodeId "
        "(MOTOR_L, MOTOR_R, RIM_L, RIM_R, IMU); non-finite floats are the strings "
        "NaN, Infinity, -Infinity."
    )
    return schema


def _open_channel(topic: str, name: str, summary: str, description: str, properties: dict[str, Any]) -> ChannelSpec:
    """A channel whose schema is an open object with its expected properties documented."""
    schema = {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": name,
        "description": description,
        "type": "object",
        "properties": properties,
        "additionalProperties": True,
    }
    return ChannelSpec(topic, name, schema, summary)


CHANNELS: dict[str, ChannelSpec] = {
    spec.topic: spec
    for spec in (
        ChannelSpec(CAN_RX, "hfmcd.CanFrame", CAN_FRAME_SCHEMA, "every CAN frame received, with its E2E status"),
        ChannelSpec(CAN_TX, "hfmcd.CanFrame", CAN_FRAME_SCHEMA, "every CAN frame the daemon sent"),
        ChannelSpec(TICK, "hfmcd.TickInput", _tick_schema(), "the core's input each control period (replay reads it)"),
        _open_channel(
            STATE,
            "hfmcd.State",
            "observer state estimate",
            "Observer estimate each period: x = (θ̇, φ̇, θ, φ, d_θ, d_φ) of (3.9), wheel speeds, situation.",
            {
                "tick": {"type": "integer"},
                "theta_dot_rad_s": _NUMBER,
                "phi_dot_rad_s": _NUMBER,
                "theta_rad": _NUMBER,
                "phi_rad": _NUMBER,
                "d_theta_nm": _NUMBER,
                "d_phi_nm": _NUMBER,
                "situation": {"description": "level ground, slope or wheelie (§3.4.4)"},
            },
        ),
        _open_channel(
            COMMAND,
            "hfmcd.Command",
            "motor torque commands with each controller's contribution",
            "Torque command per wheel (N·m at the wheel, forward positive) and each controller's share.",
            {
                "tick": {"type": "integer"},
                "torque_l_nm": _NUMBER,
                "torque_r_nm": _NUMBER,
                "mode": {"description": "MotorMode per wheel"},
                "contributions": {
                    "type": "object",
                    "description": "controller name -> its torque contribution (per wheel)",
                },
            },
        ),
        _open_channel(
            SAFETY,
            "hfmcd.Safety",
            "safety state, faults and transitions with reasons",
            "Safety state machine: state, active faults and each transition with its reason.",
            {
                "tick": {"type": "integer"},
                "state": {"description": "SafetyState (0 STANDBY .. 5 ESTOP)"},
                "previous": {"description": "SafetyState before a transition"},
                "faults": {"type": "array", "description": "active interlocks"},
                "reason": {"type": "string"},
            },
        ),
        _open_channel(
            PARAMS,
            "hfmcd.ParamChange",
            "parameter changes",
            "A change of the parameter set: which parameters, old and new values, who asked.",
            {
                "changes": {"type": "object", "description": "name -> {old, new}"},
                "source": {"type": "string"},
                "accepted": _BOOL,
                "error": {"type": "string"},
            },
        ),
        _open_channel(
            LOOP,
            "hfmcd.LoopTiming",
            "loop timing statistics",
            "Loop timing statistics over a window: period error percentiles, overruns, record drops.",
            {
                "period_ns": {"type": "integer"},
                "ticks": {"type": "integer"},
                "overruns": {"type": "integer"},
                "consecutive_overruns": {"type": "integer"},
            },
        ),
    )
}

TOPICS: frozenset[str] = frozenset(CHANNELS)

_FRAME_FLAGS = ("is_extended_id", "is_remote", "is_fd")
_FD_FLAGS = ("bitrate_switch", "error_state_indicator")
_FRAME_KEYS = frozenset(("arbitration_id", "data", "dlc", "is_error", "status", "channel", *_FRAME_FLAGS, *_FD_FLAGS))


def _status_name(status: Any) -> str:
    if isinstance(status, str):
        if status not in RxStatus.__members__:
            raise ValueError(f"status {status!r} is not an RxStatus name")
        return status
    return RxStatus(status).name


def can_frame_object(t_ns: int, frame: Mapping[str, Any] | tuple[Any, ...]) -> dict[str, Any]:
    """The `/can/*` JSON object of one frame (see the module docstring for the forms).

    Raises ValueError naming the key that is unknown, missing or wrong.
    """
    if isinstance(frame, tuple):
        if len(frame) not in (2, 3):
            raise ValueError(f"a CAN frame tuple is (arbitration_id, data[, status]), got {len(frame)} items")
        data = bytes(frame[1])
        out = {
            "t_ns": int(t_ns),
            "arbitration_id": int(frame[0]),
            "data": data.hex(),
            "dlc": len(data),
            "is_error": False,
            "is_extended_id": False,
            "is_remote": False,
            "is_fd": False,
        }
        if len(frame) == 3 and frame[2] is not None:
            out["status"] = _status_name(frame[2])
        return out
    unknown = set(frame) - _FRAME_KEYS
    if unknown:
        raise ValueError(f"unknown CAN frame key(s) {sorted(unknown)}")
    try:
        data = bytes(frame["data"])
        arbitration_id = int(frame["arbitration_id"])
    except KeyError as exc:
        raise ValueError(f"CAN frame without {exc.args[0]!r}") from None
    out: dict[str, Any] = {
        "t_ns": int(t_ns),
        "arbitration_id": arbitration_id,
        "data": data.hex(),
        "dlc": int(frame.get("dlc", len(data))),
        "is_error": bool(frame.get("is_error", False)),
    }
    for key in _FRAME_FLAGS:
        out[key] = bool(frame.get(key, False))
    if out["is_fd"]:
        for key in _FD_FLAGS:
            out[key] = bool(frame.get(key, False))
    channel = frame.get("channel")
    if channel is not None:
        out["channel"] = channel if isinstance(channel, (str, int)) else str(channel)
    status = frame.get("status")
    if status is not None:
        out["status"] = _status_name(status)
    return out
