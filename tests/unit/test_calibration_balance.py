"""φ0 from a held wheelie (hfmcd.commissioning.balance), on synthetic ticks with exact values.

The simulated rider's wheelie (40/75/120 kg) is in tests/integration/test_commissioning_sim.py;
here the session is fed what a held balance looks like, so every number is known.
"""

from __future__ import annotations

import math

import pytest

from hfmcd.commissioning.balance import MGL_UNCERTAINTY, BalanceConfig, BalanceSession
from hfmcd.commissioning.session import RefusalCode, SessionState
from hfmcd.core import Estimate
from hfmcd.errors import ParameterError
from hfmcd.estimation import Situation
from hfmcd.sim.closedloop import ALL_VALID
from hfmcd.types import GRAVITY_M_S2, NODE_COUNT, ChairModel, NodeId, TickInput

DT = 0.002
CFG = BalanceConfig(mgl_nm_per_rad=400.0, timeout_s=20.0)


def tick(k: int, rim_nm: float = 0.0, valid=ALL_VALID) -> TickInput:
    return TickInput(tick=k, rim_torque_l_nm=rim_nm / 2, rim_torque_r_nm=rim_nm / 2, valid=valid)


def estimate(pitch: float, speed: float = 0.0) -> Estimate:
    return Estimate(speed, speed / 0.3, 0.0, 0.0, pitch, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    Situation.WHEELIE, 0.0)


def held_wheelie(session: BalanceSession, *, pitch=0.21, torque=2.0, accel=0.0,
                 wobble=0.0, lift_s=1.0, hold_s=3.0, lower_s=1.0):
    """On the casters for 0.5 s, lift, hold (with a ±wobble square wave), lower."""
    k, st = 0, None
    plan = [(0.5, lambda u: 0.0), (lift_s, lambda u: pitch * u),
            (hold_s, lambda u: pitch + (wobble if int(u * 40) % 2 else -wobble)),
            (lower_s, lambda u: pitch * (1 - u)), (0.5, lambda u: 0.0)]
    v = 0.3
    for dur, shape in plan:
        n = round(dur / DT)
        for i in range(n):
            held = dur == hold_s
            if held:
                v += accel * DT
            st = session.step(tick(k, torque if held else 0.0), estimate(shape(i / n), v))
            k += 1
            if st.state.terminal:
                return st
    return st


def test_phi0_is_the_held_pitch_corrected_by_torque_and_acceleration() -> None:
    st = held_wheelie(BalanceSession(CFG), pitch=0.21, torque=4.0, accel=0.01)
    assert st.state == SessionState.DONE, st.prompt
    r = st.result
    # (3.3) averaged: φ0 = φ̄ + τ̄/(m g l) + ā/g
    assert r.mean_pitch_rad == pytest.approx(0.21)
    assert r.mean_torque_nm == pytest.approx(4.0)
    assert r.mean_accel_m_s2 == pytest.approx(0.01, rel=1e-6)
    assert r.phi0_rad.value == pytest.approx(0.21 + 4.0 / 400.0 + 0.01 / GRAVITY_M_S2)
    assert r.correction_bound_rad == pytest.approx(MGL_UNCERTAINTY * 4.0 / 400.0)
    assert r.phi0_rad.windows[0].samples == 1000
    assert r.parameters() == {"chair.phi0_rad": r.phi0_rad.value}


def test_it_waits_for_the_casters_to_come_down_and_keeps_the_steadiest_window() -> None:
    session = BalanceSession(CFG)
    states = []
    k = 0
    for p, n in ((0.0, 250), (0.21, 1500), (0.0, 10)):
        for _ in range(n):
            states.append(session.step(tick(k), estimate(p)))
            k += 1
    assert states[1100].phase == "balancing"       # lifted, but no whole window yet
    assert states[1400].phase == "holding" and "lower the casters" in states[1400].prompt
    assert states[-1].state == SessionState.DONE
    assert states[-1].result.pitch_std_rad == 0.0          # the hold was perfectly still


def test_the_standard_error_counts_batches_not_samples() -> None:
    # a ±1 mrad square wobble flipping every 75 ms: 1000 samples, but correlated over 37;
    # a 2 s window holds 26.7 half-waves, so its mean is off the centre by up to 1/26.7
    # of a mrad depending on the phase — which s/√n = 0.032 mrad would understate and the
    # batch means (10 of 200 ms) do not
    st = held_wheelie(BalanceSession(CFG), wobble=0.001)
    assert st.state == SessionState.DONE
    r = st.result
    assert r.pitch_std_rad == pytest.approx(0.001, rel=0.01)
    naive = r.pitch_std_rad / math.sqrt(1000)
    assert r.phi0_rad.std_error > 1.5 * naive
    assert abs(r.mean_pitch_rad - 0.21) < 3.0 * r.phi0_rad.std_error


@pytest.mark.parametrize(("kw", "what"), [
    (dict(wobble=0.01), "std"),               # 10 mrad of wobble > 5 mrad
    (dict(torque=12.0), "torque"),            # beyond 8 N·m
    (dict(accel=0.1), "acceleration"),        # beyond 0.05 m/s²
])
def test_an_unsteady_balance_is_refused_with_the_steadiest_figures(kw, what) -> None:
    st = held_wheelie(BalanceSession(BalanceConfig(mgl_nm_per_rad=400.0, timeout_s=6.0)),
                      hold_s=10.0, **kw)
    assert st.state == SessionState.REFUSED and st.refusal.code == RefusalCode.NO_BALANCE
    assert "steadiest wheelie window" in st.refusal.message and what in st.refusal.message


def test_no_wheelie_at_all_is_refused_when_time_is_up() -> None:
    session = BalanceSession(BalanceConfig(timeout_s=1.0))
    st = None
    for k in range(600):
        st = session.step(tick(k), estimate(0.0))
    assert st.refusal.code == RefusalCode.NO_BALANCE
    assert "no wheelie was held" in st.refusal.message


def test_it_must_start_on_the_casters() -> None:
    st = BalanceSession(CFG).step(tick(0), estimate(0.2))
    assert st.state == SessionState.REFUSED and st.refusal.code == RefusalCode.NOT_STILL


def test_missing_samples_or_estimate_are_refused() -> None:
    bad = tuple(n != NodeId.RIM_L for n in range(NODE_COUNT))
    assert BalanceSession(CFG).step(tick(0, valid=bad), estimate(0.0)).refusal.code == \
        RefusalCode.NODE_INVALID
    st = BalanceSession(CFG).step(tick(0), None)
    assert st.refusal.code == RefusalCode.NODE_INVALID and "estimate" in st.refusal.message


def test_default_mgl_is_from_the_chair_model() -> None:
    chair = ChairModel(J_theta=9.0, wheel_radius_m=0.3)
    assert BalanceConfig(chair=chair).mgl == pytest.approx(100.0 * GRAVITY_M_S2 * 0.45)


@pytest.mark.parametrize(("field", "value"), [
    ("window_s", 0.05), ("batches", 1), ("mgl_nm_per_rad", 1.0), ("min_lift_rad", 0.0),
    ("dt", 0.5)])
def test_bad_configuration_names_the_parameter(field, value) -> None:
    with pytest.raises(ParameterError) as e:
        BalanceConfig(**{field: value})
    assert e.value.name == field
