"""One-hand propulsion: the latched synchronising coefficient K (chapter 6, (6.1), §6.3.1).

A rider with one usable hand pushes one rim (the *pushed* side p; the other side o). Fig. 6.3
feeds the pushed rim's torque to both wheels' feedforward assist in proportion to the
synchronising coefficient K ∈ [0, 1], and cancels the lateral disturbance that the one-sided
push is (§4.3) in the same proportion:

    K = 1   both wheels get the same assist and the push imbalance is cancelled: straight;
    K = 0   only the pushed wheel is assisted and nothing keeps the heading: the chair turns.

K from the torque rate (6.1), with the sigmoid's sign symmetry written out:

    K_raw = 1 / (1 + exp(−β_o (sgn(τ_p) τ̇_p − τ̇_0)))                                (6.1)

(6.1) reads K = sgn(τ) / (1 + e^{−β_o(τ̇ − τ̇_0)}). For a forward push (τ > 0) the two are the
same. Since K multiplies |τ_p| (so that K|τ_p| = sgn(τ_p) K_raw |τ_p| = K_raw τ_p keeps the
push's direction), this block returns K_raw ∈ [0, 1] as K and uses the rate of the push's
*magnitude*, sgn(τ_p) τ̇_p = d|τ_p|/dt, so that a backward push behaves as the mirror image of
a forward one instead of synchronising on its release. τ̇_p comes from the filtered derivative
s/(T_d s + 1) of τ_p, discretised once (Tustin by default).

Latch (§6.3.1): "a limitation is applied to K so that K will not be bigger than 1. Once K
becomes 1, the value will be held on until the velocity of the wheelchair and the torque τ
become 0, which represents that the wheelchair stops." So:

- it latches on the tick K_raw ≥ ``latch_level`` (default 0.99: the sigmoid reaches 1 only
  asymptotically; at β_o = 1 s/(N·m) that is τ̇ ≥ τ̇_0 + 4.6 N·m/s) — a sharp push, the
  circled rate peak of fig. 6.4;
- while latched K = 1, whatever the rate does (the release of the push drives τ̇ negative);
- it releases once the chair has *stayed* stopped with the hand off the rim for
  ``release_hold_s``: |ω| ≤ ``release_speed_rad_s`` **and** |τ_p| ≤ ``release_torque_nm`` on
  every tick of that time; from then K is K_raw again. A push against a kerb (τ held,
  ω = 0) or coasting (τ = 0, ω ≠ 0) keeps it. "The wheelchair stops" is a state, not an
  instant: a stroke from rest begins with the chair still and, after a light jab, the
  torque back under 1 N·m for a few tens of milliseconds before the stroke builds; a
  release on that instant dropped the latch of every 3 N·m jab from rest, and the chair,
  K = 0 for the whole first stroke, turned on (135° on the course of fig. 6.8).

Lower limit of the jab (docs/control-ch5-6.md). K latches when the filtered rate reaches
τ̇_L = τ̇_0 + ln(l/(1 − l))/β_o (24.6 N·m/s at the defaults, l the latch level). A jab of
height j over T_j (raised cosine) has the rate peak π j/T_j; the filter s/(T_d s + 1)
passes a fraction of it (0.32 for T_j = 80 ms, T_d = 60 ms), so a jab latches from
j ≥ τ̇_L T_j/(0.32 π) ≈ 2.0 N·m (less on a rising stroke, whose own rate adds). The rim
sensors' noise (0.2 N·m RMS per 2 ms sample, white) reaches the filtered rate with
3.3 N·m/s RMS and peaks at 14 N·m/s over 100 s: τ̇_L is 7.5 σ away, so noise alone does
not latch; T_d = 20 ms let it (σ ≈ 9 N·m/s).

Outputs per wheel (N·m, forward positive), for the core to combine:

    assist_input_p = τ_p,  assist_input_o = τ_o + K (τ_p − τ_o)
        the human torque each wheel's feedforward assist (4.2) should amplify;
    torque_p = −K (τ_p − τ_o)/2,  torque_o = +K (τ_p − τ_o)/2
        motor torques cancelling the measured push imbalance d_lat (the force-type lateral
        rejection of (4.9), (4.10) with the disturbance measured rather than observed).
        They sum to zero: they act on the lateral (difference) channel only and leave the
        forward drive as it is (§4.3.4's independence of the two controls).

With K = 1 both wheels then carry τ_p/2 of human-plus-balancing torque and the same assist;
with K = 0 the outputs are the plain rim torques and zero balancing torque. The lateral
controller C₂ of §4.3 (other disturbances: a cross slope) may be weighted by K too.
Non-finite input: all outputs zero, state held, counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.control.discrete import METHODS, DiscreteTF
from hfmcd.errors import ParameterError
from hfmcd.types import require_positive, require_range

HANDS = ("left", "right")


def sigmoid(z: float) -> float:
    """1/(1 + e^{−z}) without overflow for large |z|."""
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


@dataclass(frozen=True, slots=True)
class OneHandConfig:
    """Parameters of one-hand propulsion (SI).

    dt                          sample period, s (default 0.002)
    hand                        the pushed rim, "left" or "right" (default "right")
    beta_s_per_nm               β_o of (6.1), s/(N·m) (default 1.0, §6.3.1)
    rate_threshold_nm_s         τ̇_0 of (6.1), N·m/s (default 20.0, §6.3.1)
    latch_level                 K_raw at which K counts as 1 and latches, in (0.5, 1)
                                (default 0.99)
    derivative_time_constant_s  T_d of the rate filter s/(T_d s + 1), s (default 0.06: a
                                pole at 17 rad/s, still above a push's few Hz; at 0.02 s
                                the rim sensors' 0.2 N·m of noise became ~9 N·m/s of
                                rate and latched K hands off — measured on the one-hand
                                course of fig. 6.8, tests/integration/test_closed_loop_onehand.py)
    release_speed_rad_s         |ω| at or below which the chair counts as stopped (default
                                0.05 rad/s, 1.5 cm/s at the rim)
    release_torque_nm           |τ_p| at or below which the hand counts as off (default 1.0)
    release_hold_s              how long the chair must stay stopped, hand off, before K
                                releases, s (default 0.3: longer than the dip after a
                                jab, shorter than a rider's pause at rest)
    method                      discretisation of the rate filter, "bilinear" (default) or
                                "zoh"

    §6.3.1 gives β_o = 1.0 and τ̇_0 = 20 without units; they are read here as s/(N·m) and
    N·m/s. Values outside the ranges above are refused with a ParameterError naming them.
    """

    dt: float = 0.002
    hand: str = "right"
    beta_s_per_nm: float = 1.0
    rate_threshold_nm_s: float = 20.0
    latch_level: float = 0.99
    derivative_time_constant_s: float = 0.06
    release_speed_rad_s: float = 0.05
    release_torque_nm: float = 1.0
    release_hold_s: float = 0.3
    method: str = "bilinear"

    def __post_init__(self) -> None:
        for name in ("dt", "beta_s_per_nm", "derivative_time_constant_s",
                     "release_speed_rad_s", "release_torque_nm"):
            require_positive(name, getattr(self, name))
        require_range("rate_threshold_nm_s", self.rate_threshold_nm_s, 0.0, 1e6, "N·m/s")
        require_range("release_hold_s", self.release_hold_s, 0.0, 60.0, "s")
        if not (isinstance(self.latch_level, (int, float)) and 0.5 < self.latch_level < 1.0):
            raise ParameterError("latch_level", self.latch_level, "must be in (0.5, 1)")
        if self.hand not in HANDS:
            raise ParameterError("hand", self.hand, f"must be one of {HANDS}")
        if self.method not in METHODS:
            raise ParameterError("method", self.method, f"must be one of {METHODS}")


class OneHandState(NamedTuple):
    """Rate-filter memory, the latch, the ticks the chair has been stopped while latched,
    and the count of ticks with non-finite input."""

    rate_filter: tuple[float, ...] = (0.0,)
    latched: bool = False
    bad_input_count: int = 0
    stopped_ticks: int = 0


class OneHandOutput(NamedTuple):
    """Result of one tick (N·m, forward positive; see the module docstring)."""

    assist_input_l_nm: float     # human torque the left wheel's feedforward assist amplifies
    assist_input_r_nm: float
    torque_l_nm: float           # balancing motor torque, left (torque_l + torque_r = 0)
    torque_r_nm: float
    K: float                     # synchronising coefficient used, in [0, 1]
    K_raw: float                 # the sigmoid (6.1) before the latch
    latched: bool
    rate_nm_s: float             # filtered τ̇ of the pushed rim
    input_fault: bool


_ZERO_OUTPUT = OneHandOutput(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0.0, True)


class OneHandPropulsion:
    """The synchronising coefficient K of (6.1) with the latch of §6.3.1.

    ``step(state, rim_torque_l_nm, rim_torque_r_nm, omega_rad_s)``: the two rim torques
    (N·m, forward positive) and the chair's forward speed as the mean wheel speed (rad/s),
    used only for the latch release.
    """

    __slots__ = ("config", "rate_filter", "_right", "_beta", "_rate0", "_latch",
                 "_w_rel", "_t_rel", "_hold")

    def __init__(self, config: OneHandConfig | None = None) -> None:
        cfg = OneHandConfig() if config is None else config
        if not isinstance(cfg, OneHandConfig):
            raise ParameterError("config", cfg, "must be a OneHandConfig")
        self.config = cfg
        # filtered derivative s/(T_d s + 1), discretised once
        self.rate_filter = DiscreteTF(num=(1.0, 0.0), den=(cfg.derivative_time_constant_s, 1.0),
                                      dt=cfg.dt, method=cfg.method)  # type: ignore[arg-type]
        self._right = cfg.hand == "right"
        self._beta = cfg.beta_s_per_nm
        self._rate0 = cfg.rate_threshold_nm_s
        self._latch = cfg.latch_level
        self._w_rel = cfg.release_speed_rad_s
        self._t_rel = cfg.release_torque_nm
        self._hold = max(1, round(cfg.release_hold_s / cfg.dt))   # ticks stopped to release

    def initial_state(self) -> OneHandState:
        """Unlatched, rate filter at rest."""
        return OneHandState(rate_filter=self.rate_filter.initial_state(), latched=False,
                            bad_input_count=0)

    def step(self, state: OneHandState, rim_torque_l_nm: float, rim_torque_r_nm: float,
             omega_rad_s: float) -> tuple[OneHandState, OneHandOutput]:
        """One tick: (next state, output)."""
        if not (math.isfinite(rim_torque_l_nm) and math.isfinite(rim_torque_r_nm)
                and math.isfinite(omega_rad_s)):
            return (state._replace(bad_input_count=state.bad_input_count + 1), _ZERO_OUTPUT)
        if self._right:
            tp, to = rim_torque_r_nm, rim_torque_l_nm
        else:
            tp, to = rim_torque_l_nm, rim_torque_r_nm
        filt, rate = self.rate_filter.step(state.rate_filter, tp)
        mag_rate = rate if tp >= 0.0 else -rate                  # d|τ_p|/dt
        k_raw = sigmoid(self._beta * (mag_rate - self._rate0))  # (6.1)
        latched = state.latched
        stopped = 0
        if latched and abs(omega_rad_s) <= self._w_rel and abs(tp) <= self._t_rel:
            stopped = state.stopped_ticks + 1
            if stopped >= self._hold:
                latched, stopped = False, 0                      # stayed stopped, hand off
        if not latched and k_raw >= self._latch:
            latched = True                                       # "once K becomes 1"
        k = 1.0 if latched else k_raw
        imbalance = tp - to
        sync_o = to + k * imbalance
        bal = 0.5 * k * imbalance
        if self._right:
            out = OneHandOutput(sync_o, tp, bal, -bal, k, k_raw, latched, rate, False)
        else:
            out = OneHandOutput(tp, sync_o, -bal, bal, k, k_raw, latched, rate, False)
        return OneHandState(filt, latched, state.bad_input_count, stopped), out
