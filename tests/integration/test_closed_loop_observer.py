"""Chapter 3's claims through the whole core, in closed loop with the simulator.

The experiments are in :mod:`hfmcd.sim.experiments` (the same runs ``bench/accuracy.py``
prints); each test states the claim, the figure and why its tolerance is what it is.
"""

from __future__ import annotations

import math

import pytest

from hfmcd.sim import experiments as ex
from hfmcd.estimation import Situation


def test_low_speed_velocity_with_a_coarse_encoder() -> None:
    """Fig. 3.10: the differentiated encoder is noisy and late at low speed, the observer is
    not. 256 counts/rev (7.4 mm of travel per count), samples at 0.05–0.3 m/s.

    A difference over n periods carries the quantisation of two readings, q r √(2/12)/(n dt):
    1.5 m/s for one period, 0.15 m/s for ten (the measured 0.62 and 0.11 m/s are below,
    since counts are correlated); the observer fuses the model, the gyro and the
    accelerometer, so it must beat both by far: a tenth of the ten-period difference and a
    hundredth of the one-period one (measured 1.7 mm/s: 15× and 370× margins left for
    neither). The appendix B speed observers (per wheel) must beat the ten-period
    difference by 4× (measured 7.7×): at 256 counts their latched error is what they have."""
    r = ex.low_speed_velocity(256)
    assert r.samples > 2000                         # > 4 s of low-speed driving scored
    assert r.observer_rms_m_s < 0.1 * r.fd10_rms_m_s
    assert r.observer_rms_m_s < 0.01 * r.fd1_rms_m_s
    assert r.speed_observer_rms_m_s < 0.25 * r.fd10_rms_m_s


@pytest.mark.parametrize("situation", ["level", "slope", "wheelie"])
def test_pitch_recovers_from_a_gyro_impulse(situation: str) -> None:
    """Figs. 3.11, 3.12: 2 rad/s for 50 ms added to the gyro (0.1 rad integrated) at rest,
    climbing a 1:20 ramp and in a balanced wheelie. Claim: the observer is back within 0.5°
    and stays there within 2 s (the observer's slowest closed-loop time constant is 0.25 s:
    from ~9° of peak error, ln(9/0.5)·0.25 s = 0.72 s, plus margin for the disturbance states
    that take up part of the impulse); integrating the gyro keeps at least 0.09 rad of error
    (the impulse's 0.1 rad less the gyro noise's random walk, 0.003 rad/s·√(dt·t) < 1 mrad,
    with the uncalibrated part of the bias adding to it)."""
    r = ex.gyro_impulse(situation)
    assert r.recovery_s < 2.0
    assert r.integration_error_rad > 0.09
    assert r.peak_error_rad > 0.05                  # the impulse did reach the estimate


@pytest.mark.slow
def test_pitch_under_a_drifting_gyro_bias() -> None:
    """A bias drifting 0 → 0.02 rad/s over 60 s while the chair keeps moving (the standstill
    calibration cannot help). Claim: φ̂'s error stays the observer's quasi-static response
    to the bias, x̂ − x = (I − M)⁻¹ L [0, b, 0]ᵀ (0.38 rad per rad/s: 0.43° at the end), not
    the integral (0.6 rad = 34°). Peak within 1.25 × that (the walk of the simulated gyro's
    own bias, 2e-4 rad/s/√s · √62 s = 1.6 mrad/s, is 8 % of the drift at 1σ, plus the
    pitch noise of ~0.03°); the integrated gyro is off by more than half of ∫b dt."""
    r = ex.gyro_bias_drift()
    assert r.peak_error_rad < 1.25 * r.closed_form_rad
    assert r.peak_error_rad > 0.5 * r.closed_form_rad      # the drift was seen at all
    assert r.integration_error_rad > 0.5 * 0.5 * r.drift_rad_s * r.duration_s


def test_slope_and_wheelie_are_told_apart() -> None:
    """Fig. 3.14 / §3.4.4 in closed loop: on the 1:20 ramp (the roll-back run) and in a 4 s
    wheelie, the core's situation against the truth, scored after 1.5 s of settling from
    each change of the truth (observer 0.25 s + classifier filter 0.5 s + hold 0.5 s,
    rounded up). Claim: at least 99 % right, with the situation of interest scored for
    more than 3 s."""
    slope = ex.classification(ex.rollback_trace(duration_s=20.0), "slope", Situation.SLOPE)
    wheelie = ex.classification(ex.wheelie_trace(), "wheelie", Situation.WHEELIE)
    for c in (slope, wheelie):
        assert c.of_interest * 0.002 > 3.0
        assert c.accuracy >= 0.99, c
    assert math.isfinite(slope.accuracy)


# ------------------------------------------------------------- ten minutes of standstill

STANDSTILL_S = 600.0


@pytest.fixture(scope="module")
def standstill(request):
    """10 min, rider seated, hands off, CONVENTIONAL assist selected (ACTIVE from 1 s).

    300 000 periods cost 30–50 s of CPU on this machine, more than a default run should
    spend on one claim: the tests using this run only when selected with ``-m slow``.

    A lean loop (the closed loop of hfmcd.sim.closedloop without LoopSample, the truth read
    once per second) so that 300 000 periods fit the test budget; per second it keeps the
    extremes of the commands and of the estimate, the core's gyro-bias estimate and the
    truth."""
    import numpy as np

    from hfmcd.core import build_core

    if "slow" not in (request.config.getoption("markexpr") or "").replace("not slow", ""):
        pytest.skip("10 min of simulated standstill (30–50 s of CPU): run with -m slow")
    from hfmcd.sim.closedloop import tick_input_from_readings
    from hfmcd.sim.simulation import ChairSimulation
    from hfmcd.types import AssistMode, MotorMode, OperatorRequest

    cfg = ex.config()
    core = build_core(cfg)
    sim = ChairSimulation(ex.standstill_scenario(STANDSTILL_S), dt=cfg.dt)
    state = core.initial_state()
    readings, mode = sim.readings, MotorMode.DISABLED
    request = OperatorRequest(assist_mode=AssistMode.CONVENTIONAL)
    per_s = round(1.0 / cfg.dt)
    rows, states = [], set()
    tq = v = phi = 0.0
    for tick in range(round(STANDSTILL_S / cfg.dt)):
        state, out = core.step(state, tick_input_from_readings(tick, readings, request, mode))
        mode = out.motor_mode
        readings = sim.step(out.torque_l_nm, out.torque_r_nm)
        e = out.estimate
        tq = max(tq, abs(out.torque_l_nm), abs(out.torque_r_nm))
        v = max(v, abs(e.velocity_m_s))
        phi = max(phi, abs(e.pitch_rad))
        states.add(out.safety.state)
        if (tick + 1) % per_s == 0:
            tr = sim.truth()
            rows.append((tr.t_s, tq, v, phi, e.velocity_m_s - tr.speed_m_s,
                         e.pitch_rad - tr.pitch_rad, state.gyro_bias.bias_rad_s,
                         tr.pitch_gyro_bias_rad_s, tr.x_m, tr.y_m, tr.heading_rad))
            tq = v = phi = 0.0
    return cfg, np.array(rows), states


@pytest.mark.slow
def test_ten_minutes_of_standstill_through_the_core(standstill) -> None:
    """The observer's zero-velocity, level-ground fixed point through the whole core.

    Bounds, with their reasons:
    - the safety state machine arms once and stays ACTIVE (no spurious interlock in 10 min);
    - commands stay small: |τ| < 2.5 N·m per wheel, a seventh of a light push (18 N·m).
      They are sensor noise through the assist, the attenuation and above all the
      force-type lateral observer (σ ≈ 0.35 N·m per wheel in a 1-min run); 2.5 N·m is 7σ,
      beyond the ~5σ that 300 000 samples reach;
    - |v̂| < 10 mm/s and |φ̂| < 0.5°: the observer's response to an uncalibrated gyro bias is
      −0.62 m/s and +0.38 rad per rad/s (docs/estimation.md §5); the simulated bias walks
      2e-4 rad/s/√s, ≤ 15 mrad/s in 10 min at 3σ (9 mm/s, 0.33°);
    - no drift beyond that response: per minute, the mean of v̂ − v less the closed form of
      the residual bias (true bias − calibrated bias − the core's estimate, sampled each second) is within
      0.5 mm/s (a minute's mean of the velocity noise, σ ≈ 1.3 mm/s at 0.25 s correlation,
      is ~0.1 mm/s; the residual bias sampled once a second adds as much)."""
    import numpy as np

    cfg, rows, states = standstill
    t, tq, v, phi = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
    assert states == {ex.SafetyState.STANDBY, ex.SafetyState.ACTIVE}
    assert tq[t > 1.0].max() < 2.5
    assert v.max() < 0.010 and phi.max() < math.radians(0.5)
    per_bias = ex.observer_bias_response(cfg)
    r = cfg.chair.wheel_radius_m
    # the core sees the gyro less its calibrated bias (the simulated chair's calibration,
    # hfmcd.sim.truth), and estimates what is left of it
    residual = rows[:, 7] - (cfg.correction.pitch_gyro_bias_rad_s + rows[:, 6])
    minute = lambda x: x[: len(x) // 60 * 60].reshape(-1, 60).mean(axis=1)     # noqa: E731
    drift = minute(rows[:, 4]) - r * per_bias[0] * minute(residual)
    assert np.abs(drift).max() < 5e-4
