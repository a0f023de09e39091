"""The core under gaps in its inputs: stale nodes for long stretches, count jumps.

The reproduction of the vcan-soak report (rider torque estimate 7.7 MN·m at rest after a
starved loop): the chair at rest, a rim offset of 0.3 N·m, the motor and rim nodes stale
for 500 periods then valid for 3, over and over. Appendix B's speed observer predicted
through every gap and then corrected with its one-period gain; the error transition of
such a cycle has a spectral radius of ~45 (InstantaneousSpeedObserver.gap_spectral_radius),
and the estimate grew 29 → −1.2e3 → 5.2e4 → −2.3e6 → 1.0e8 N·m.
"""

from __future__ import annotations

import math

import pytest

from hfmcd.core import MAX_WHEEL_RATE_RAD_S, Core, CoreConfig
from hfmcd.types import GRAVITY_M_S2, NODE_COUNT, AssistMode, NodeId, OperatorRequest, TickInput

CORE = Core(CoreConfig())
ALL = (True,) * NODE_COUNT
STALE = tuple(i not in (NodeId.MOTOR_L, NodeId.MOTOR_R, NodeId.RIM_L, NodeId.RIM_R) for i in range(NODE_COUNT))


class Feed:
    """Ticks of a chair at rest, level, rims reading ``rim_nm`` each."""

    def __init__(self, rim_nm: float = 0.3) -> None:
        self.s = CORE.initial_state()
        self.k = 0
        self.rim = rim_nm
        self.enc = [1000, 3000]

    def tick(self, valid: tuple[bool, ...] = ALL):
        t = TickInput(tick=self.k, encoder_count_l=self.enc[0], encoder_count_r=self.enc[1],
                      rim_torque_l_nm=self.rim, rim_torque_r_nm=self.rim, accel_z_m_s2=GRAVITY_M_S2,
                      valid=valid, request=OperatorRequest(AssistMode.CONVENTIONAL))
        self.s, out = CORE.step(self.s, t)
        self.k += 1
        return out


@pytest.mark.parametrize("gap, run", [(50, 1), (250, 1), (500, 3), (2500, 5)])
def test_long_stale_stretches_at_rest_leave_the_estimates_bounded(gap, run):
    f = Feed()
    for _ in range(1000):
        f.tick()
    for _ in range(8):
        for _ in range(gap):
            f.tick(STALE)
        for _ in range(run):
            out = f.tick()
            e = out.estimate
            # at rest, 0.6 N·m on the rims: the estimate may show that and the observers'
            # restart transient, not more than half the rim-disagreement bound (10 N·m)
            assert abs(e.rider_torque_est_nm) < 5.0, (gap, run, e)
            assert abs(e.omega_l_rad_s) < 0.77 and abs(e.omega_r_rad_s) < 0.77   # < 1 count/period


def test_the_reaction_torque_observer_gives_no_estimate_while_the_wheel_speed_is_lost():
    f = Feed(rim_nm=0.0)
    for _ in range(500):
        f.tick()
    n = CORE.speed.max_predict_periods
    outs = [f.tick(STALE) for _ in range(n + 5)]
    assert all(o.estimate.d_hat_l_nm == 0.0 and o.estimate.d_hat_r_nm == 0.0 for o in outs[n:])
    # and resumes from the held speed without a kick (the chair at rest: ~0)
    back = [f.tick() for _ in range(50)]
    assert max(abs(o.estimate.d_hat_l_nm) for o in back) < 1.0


def test_a_count_jump_no_wheel_can_make_in_one_period_does_not_kick_the_estimates():
    """A loop starved while the chair rolled: two samples one tick apart, seconds apart in
    time. 2000 counts in a period would be 1500 rad/s; it is re-anchored, not differentiated."""
    f = Feed(rim_nm=0.0)
    for _ in range(500):
        f.tick()
    f.enc = [(f.enc[0] + 2000) % 65536, (f.enc[1] + 2000) % 65536]
    outs = [f.tick() for _ in range(200)]
    assert f.s.enc_l.discontinuities == 1 and f.s.enc_r.discontinuities == 1
    assert max(abs(o.estimate.rider_torque_est_nm) for o in outs) < 1.0
    assert max(abs(o.estimate.velocity_m_s) for o in outs) < 0.05


def test_a_plausible_count_step_is_still_motion():
    f = Feed(rim_nm=0.0)
    for _ in range(10):
        f.tick()
    step = int(MAX_WHEEL_RATE_RAD_S * CORE.config.dt * CORE.counts_per_rev / (2 * math.pi))
    u0 = f.s.enc_l.unwrapped
    f.enc[0] += step
    f.tick()
    assert f.s.enc_l.unwrapped == u0 + step and f.s.enc_l.discontinuities == 0
