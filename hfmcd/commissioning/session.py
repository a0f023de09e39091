"""What every commissioning session shares: its state, its refusals, windows and measured values.

A session (calibration, identification, wheelie balance) is a pure state machine fed one
:class:`~hfmcd.types.TickInput` per control period. It never reads a clock (time is the
tick count times ``dt``) and does no I/O; the daemon forwards its status to the client
and, for identification, its torque to the motors. A session ends in exactly one terminal
state and then repeats its last status (and zero torque) on every further tick.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Generic, NamedTuple, TypeVar

import numpy as np

from hfmcd.errors import ParameterError
from hfmcd.types import ChairModel, NodeId, TickInput, require_positive, require_range


class SessionState(IntEnum):
    """Where a session is. DONE, REFUSED and ABORTED are terminal."""

    RUNNING = 0     # measuring (or exciting); keep going
    WAITING = 1     # an operator action is needed (see the status prompt)
    DONE = 2        # finished; the result is in the status
    REFUSED = 3     # finished without a result: the conditions were not met (see refusal)
    ABORTED = 4     # stopped while the motors were driven (identification): torque is zero

    @property
    def terminal(self) -> bool:
        return self >= SessionState.DONE


class RefusalCode(IntEnum):
    """Why a session refused or aborted. The message says the value and the limit."""

    NODE_INVALID = 1      # a node gave no valid sample (stale, CRC, counter)
    MOVED = 2             # the encoders or the gyro saw the chair move
    NOT_LEVEL = 3         # ground (or apparent IMU tilt) beyond the level tolerance
    NOISY = 4             # a sensor's noise beyond its bound
    RIM_LOADED = 5        # hands on the rims during a hands-off measurement
    OUT_OF_RANGE = 6      # a result outside what the hardware can plausibly have
    TURN_FAILED = 7       # the heading reversal was not 180° on the spot
    NOT_STILL = 8         # not at rest when the session had to start
    RIDER_TORQUE = 9      # the rider pushed during the excitation
    SAFETY_EVENT = 10     # the safety monitor reported an event
    MOTOR_FAULT = 11      # a motor node reported a fault or is not running
    OVERSPEED = 12        # faster than the excitation's bound
    TRAVEL = 13           # further than the excitation's bound
    PITCH = 14            # the frame pitched (casters lifting) during the excitation
    TIMEOUT = 15          # the session took longer than its bound
    POOR_FIT = 16         # the data did not determine the model well enough
    UNSTABLE = 17         # the proposed nominal values would not be robustly stable
    NO_BALANCE = 18       # no steady wheelie balance was held


class Refusal(NamedTuple):
    """A refusal: its code, one line that names the value and the limit, and the tick."""

    code: RefusalCode
    message: str
    tick: int

    def __str__(self) -> str:
        return f"{self.code.name.lower()}: {self.message}"


R = TypeVar("R")


class SessionStatus(NamedTuple, Generic[R]):
    """What a session says after a tick: its state and phase, a one-line prompt for the
    operator (the refusal's text once refused), progress 0..1, and the result or the
    refusal once terminal. Each session names its own: ``CalibrationStatus`` is
    ``SessionStatus[CalibrationResult]``, and so on."""

    state: SessionState
    phase: str
    prompt: str
    progress: float
    result: R | None = None
    refusal: Refusal | None = None


class Window(NamedTuple):
    """The samples a value was averaged over: ticks [start_tick, end_tick], inclusive."""

    start_tick: int
    end_tick: int
    samples: int
    duration_s: float


class Measured(NamedTuple):
    """A measured value with its standard error and the window(s) it came from (SI units)."""

    value: float
    std_error: float
    windows: tuple[Window, ...]


class ChannelStats(NamedTuple):
    mean: float
    std: float
    std_error: float      # std / √n: the samples taken as independent (white noise)


def channel_stats(x: np.ndarray) -> ChannelStats:
    """Mean, sample standard deviation and standard error of the mean of a 1-D array."""
    n = x.size
    if n < 2:
        raise ParameterError("samples", n, "must be >= 2 for a standard deviation")
    mean = float(np.mean(x))
    std = float(np.std(x, ddof=1))
    return ChannelStats(mean, std, std / math.sqrt(n))


#: The nodes every commissioning measurement needs (all of them: no torque when in doubt).
ALL_NODES = tuple(NodeId)


def first_invalid_node(t: TickInput, nodes: tuple[NodeId, ...] = ALL_NODES) -> NodeId | None:
    """The first of ``nodes`` without a valid sample this tick, or None."""
    for n in nodes:
        if not t.valid[n]:
            return n
    return None


def ticks_for(name: str, seconds: float, dt: float) -> int:
    """Whole periods in ``seconds`` (at least 1)."""
    require_positive(name, seconds)
    return max(1, round(seconds / dt))


def check_dt_and_chair(dt: float, chair: object) -> None:
    """Every session config's common fields: the control period (20 Hz .. 10 kHz, s) and
    the chair model (wheel radius, track, encoder resolution)."""
    if not isinstance(dt, float):
        raise ParameterError("dt", dt, "must be a float in [0.0001, 0.05] s")
    require_range("dt", dt, 1e-4, 0.05, "s")
    if not isinstance(chair, ChairModel):
        raise ParameterError("chair", chair, "must be a ChairModel")


def refused(state: SessionState, phase: str, progress: float, code: RefusalCode,
            message: str, tick: int) -> SessionStatus:
    """A terminal status carrying its refusal, whose text is also the prompt."""
    refusal = Refusal(code, message, tick)
    return SessionStatus(state, phase, str(refusal), progress, refusal=refusal)


def check_positive_fields(obj: object, names: tuple[str, ...]) -> None:
    """ParameterError naming the first field of ``obj`` that is not a finite number > 0."""
    for name in names:
        require_positive(name, getattr(obj, name))


def deg(rad: float) -> str:
    """An angle for a message: '1.23°'."""
    return f"{math.degrees(rad):.2f}°"
