"""Design metrics of the sensorless assist against the continuous closed loop (scipy.signal).

The metrics module writes (5.6), (5.8)–(5.11), (5.15) in closed form; every test here gets
the same quantity a second way — from the transfer function's poles, zeros and DC value,
from scipy's step and impulse responses, from the loop equations — and compares.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from hfmcd.control.metrics import (
    assist_metrics,
    closed_loop_tf,
    is_stable,
    jerk_step_response,
    robust_stability,
    stability_bound,
    velocity_step_response,
)
from hfmcd.errors import ParameterError

TABLE_5_1 = dict(J=0.024, B=0.1, J_M=0.005, B_M=0.001, A=1.0)   # normalised, Table 5.1
CHAIR = dict(J=4.6, B=0.5, J_M=1.5, B_M=0.16, A=10.0)              # SI defaults, one wheel

# relative tolerance against scipy's lti evaluation: both are double-precision evaluations of
# the same exponentials; 1e-9 leaves room for scipy's eigen-decomposition round-off on
# time constants that differ by up to 10⁴ (Table 5.1: τ_b' = 0.022 s, τ_l = 5 s)
REL = 1e-9

pos = st.floats(min_value=1e-3, max_value=1e3)


def design(**kw: float) -> dict[str, float]:
    return dict(TABLE_5_1, **kw)


@pytest.mark.parametrize("params", [TABLE_5_1, CHAIR], ids=["table5.1", "chair"])
def test_time_constants_and_gain_are_the_poles_zero_and_dc_of_5_2(params: dict[str, float]) -> None:
    m = assist_metrics(**params)
    num, den = closed_loop_tf(**params)
    assert np.polyval(num, 0) / np.polyval(den, 0) == pytest.approx(m.K_prime, rel=1e-12)
    poles = np.sort(np.roots(den).real)
    assert poles == pytest.approx(np.sort([-1 / m.tau_b_prime_s, -1 / m.tau_l_s]), rel=1e-10)
    assert np.roots(num).real == pytest.approx([-1 / m.tau_h_s], rel=1e-12)
    assert m.tau_h_s < m.tau_l_s
    assert m.assist_ratio_dc == pytest.approx(m.K_prime * params["B"])


def test_chair_defaults_give_the_documented_design() -> None:
    # the reasoning in sensorless.SensorlessAssistConfig: DC assist 3, τ_l ≈ J/B, τ_b' 0.44 s
    m = assist_metrics(**CHAIR)
    assert m.assist_ratio_dc == pytest.approx(3.0, abs=0.05)
    assert m.tau_l_s == pytest.approx(CHAIR["J"] / CHAIR["B"], rel=0.03)
    assert m.tau_b_prime_s == pytest.approx(0.44, abs=0.005)


@pytest.mark.parametrize("params", [TABLE_5_1, CHAIR], ids=["table5.1", "chair"])
def test_step_velocity_5_9_matches_scipy(params: dict[str, float]) -> None:
    m = assist_metrics(**params)
    t = np.linspace(0, 6 * m.tau_l_s, 4001)
    _, y = signal.step(closed_loop_tf(**params), T=t)
    assert velocity_step_response(m, t) == pytest.approx(y, rel=REL, abs=REL * np.max(y))


@pytest.mark.parametrize("params", [TABLE_5_1, CHAIR], ids=["table5.1", "chair"])
def test_jerk_5_11_matches_the_impulse_response_of_s_T(params: dict[str, float]) -> None:
    # jerk of the step response = L⁻¹{s·T(s)}: a δ(t) of weight D = lim s·T(s) plus the
    # impulse response of s·T(s) − D, which scipy's impulse() returns (it omits D)
    m = assist_metrics(**params)
    num, den = closed_loop_tf(**params)
    num_s = np.polymul(num, [1.0, 0.0])
    D = num_s[0] / den[0]
    assert m.jerk_peak == pytest.approx(D, rel=1e-12)
    assert m.jerk_peak == pytest.approx(1.0 / params["J"], rel=1e-12)
    _, rem = np.polydiv(num_s, den)
    t = np.linspace(0, 6 * m.tau_l_s, 4001)
    _, j = signal.impulse((rem, den), T=t)
    scale = np.max(np.abs(j))
    assert jerk_step_response(m, t) == pytest.approx(j, rel=REL, abs=REL * scale)


def test_jerk_peak_ratio_is_against_an_amplifier_with_the_same_dc_gain() -> None:
    m = assist_metrics(**TABLE_5_1)
    amplifier_peak = m.K_prime / m.tau_b_prime_s          # K'/(τ_b' s + 1): δ weight K'/τ_b'
    assert m.jerk_peak / amplifier_peak == pytest.approx(m.jerk_peak_ratio, rel=1e-12)
    assert m.jerk_peak_ratio == pytest.approx(m.tau_h_s / m.tau_l_s)
    assert m.jerk_peak_ratio < 1


def test_double_pole_uses_the_limit_form() -> None:
    # τ_b' = J/(B + A) = τ_l = J_M/B_M: J = 0.11 gives τ_b' = 0.1 = 0.0001/0.001
    p = design(J=0.11, J_M=0.0001)
    m = assist_metrics(**p)
    assert m.tau_b_prime_s == pytest.approx(m.tau_l_s, rel=1e-12)
    t = np.linspace(0, 2.0, 2001)
    _, y = signal.step(closed_loop_tf(**p), T=t)
    # scipy's repeated-eigenvalue exponential is the weaker side here: 1e-7 relative
    assert velocity_step_response(m, t) == pytest.approx(y, rel=1e-7, abs=1e-7 * np.max(y))
    num, den = closed_loop_tf(**p)
    _, rem = np.polydiv(np.polymul(num, [1.0, 0.0]), den)
    _, j = signal.impulse((rem, den), T=t)
    assert jerk_step_response(m, t) == pytest.approx(j, rel=1e-7, abs=1e-7 * np.max(np.abs(j)))


@settings(max_examples=60, deadline=None)
@given(pos, pos, pos, pos, pos)
def test_jerk_peak_is_the_bare_plants_for_any_design(J: float, B: float, J_M: float,
                                                      B_M: float, A: float) -> None:
    m = assist_metrics(J, B, J_M, B_M, A)
    assert m.jerk_peak == pytest.approx(1.0 / J, rel=1e-9)


# ------------------------------------------------------- two degrees of freedom
def stopping_torque_from_5_4(J: float, B: float, J_M: float, B_M: float, A: float) -> float:
    """Human torque per unit reference that makes the DC velocity of (5.4) zero:
    A/(B + A)·r + T(0)·τ = 0."""
    num, den = closed_loop_tf(J, B, J_M, B_M, A)
    T0 = np.polyval(num, 0) / np.polyval(den, 0)
    return -(A / (B + A)) / T0


@pytest.mark.parametrize("params", [TABLE_5_1, CHAIR, design(B_M=0.01)],
                         ids=["table5.1", "chair", "B_M=0.01"])
def test_stopping_force_and_door_ratio_from_the_loop_equations(params: dict[str, float]) -> None:
    m = assist_metrics(**params)
    stop = stopping_torque_from_5_4(**params)
    assert -stop == pytest.approx(m.stopping_force_ratio, rel=1e-12)
    B, A = params["B"], params["A"]
    door = B * A / (B + A)      # torque the bare plant needs to run at the free speed A r/(B+A)
    assert -stop / door == pytest.approx(m.door_ratio, rel=1e-12)


def test_table_5_1_slip_is_the_formula_with_B_M_0_01() -> None:
    # With Table 5.1's B_M = 0.001 the ratio is 0.001/1.001 and the door ratio ≈ 1/91
    # ("almost 1/100"); the text's "0.01/(1 + 0.01)" is the same formula with B_M = 0.01.
    m = assist_metrics(**TABLE_5_1)
    assert m.stopping_force_ratio == pytest.approx(0.001 / 1.001, rel=1e-12)
    assert 1 / m.door_ratio == pytest.approx(91.0, abs=0.1)
    assert assist_metrics(**design(B_M=0.01)).stopping_force_ratio == pytest.approx(0.01 / 1.01)


# ----------------------------------------------------------------- stability
def hurwitz(den: np.ndarray) -> bool:
    return bool(np.max(np.roots(den).real) < 0)


@pytest.mark.parametrize("params", [TABLE_5_1, CHAIR], ids=["table5.1", "chair"])
def test_bound_is_where_the_poles_of_5_15_cross(params: dict[str, float]) -> None:
    J_n_max, B_n_max = stability_bound(**params)
    J, B = params["J"], params["B"]
    for f in (0.999, 1.001):
        assert hurwitz(closed_loop_tf(**params, J_n=f * J_n_max, B_n=B)[1]) == (f < 1)
        assert hurwitz(closed_loop_tf(**params, J_n=J, B_n=f * B_n_max)[1]) == (f < 1)
        assert is_stable(**params, J_n=f * J_n_max, B_n=B) == (f < 1)
        assert is_stable(**params, J_n=J, B_n=f * B_n_max) == (f < 1)


def test_fig_5_18_sweep_stable_iff_nominal_within_bound() -> None:
    # fig. 5.18: J = 0.024, B = 0.1; J_n from 0.01 to 0.05, B_n from 0.01 to 0.13
    J_n_max, B_n_max = stability_bound(**TABLE_5_1)
    assert TABLE_5_1["J"] < J_n_max < 0.05 and TABLE_5_1["B"] < B_n_max < 0.13
    for J_n in np.linspace(0.01, 0.05, 17):
        for B_n in np.linspace(0.01, 0.13, 25):
            den = closed_loop_tf(**TABLE_5_1, J_n=J_n, B_n=B_n)[1]
            verdict = is_stable(**TABLE_5_1, J_n=J_n, B_n=B_n)
            assert verdict == hurwitz(den) == (J_n < J_n_max and B_n < B_n_max)
            if verdict:   # less assist when the nominal damping is low: DC gain grows with B_n
                num = closed_loop_tf(**TABLE_5_1, J_n=J_n, B_n=B_n)[0]
                dc = np.polyval(num, 0) / np.polyval(den, 0)
                dc_lower = (np.polyval(num, 0)
                            / np.polyval(closed_loop_tf(**TABLE_5_1, J_n=J_n,
                                                        B_n=0.5 * B_n)[1], 0))
                assert 0 < dc_lower < dc


@settings(max_examples=100, deadline=None)
# fb < 1: (5.15) is a strict bound, B_n = B_n_max puts a pole on the imaginary axis (hypothesis
# found fb = 1.0: roots_max = 0.0 exactly)
@given(pos, pos, pos, pos, pos, st.floats(0.01, 0.999), st.floats(0.0, 1.0, exclude_max=True),
       st.sampled_from([0.01, 1.0, 30.0, 1000.0]))
def test_is_stable_with_observer_filter_agrees_with_the_roots(
        J: float, B: float, J_M: float, B_M: float, A: float, fj: float, fb: float,
        wc_scale: float) -> None:
    # Routh on the cubic against numpy's roots of the same denominator; B_n sweeps from 0 to
    # the (5.15) bound, ω_c is taken relative to the loop's own fastest pole (B + A)/J
    J_n_max, B_n_max = stability_bound(J, B, J_M, B_M, A)
    J_n, B_n, wc = fj * J_n_max, fb * B_n_max, wc_scale * (B + A) / J
    den = closed_loop_tf(J, B, J_M, B_M, A, J_n=J_n, B_n=B_n, dob_cutoff_rad_s=wc)[1]
    roots_max = np.max(np.roots(den).real)
    off_boundary = abs(roots_max) > 1e-9 * np.max(np.abs(np.roots(den)))
    if off_boundary:   # numpy's roots cannot tell the sign of a pole on the boundary
        assert is_stable(J, B, J_M, B_M, A, J_n, B_n, dob_cutoff_rad_s=wc) == (roots_max < 0)
    if B_n >= B and off_boundary:
        # ΔB ≥ 0: every term of a2 a1 − a3 a0 is positive, so (5.15) suffices for any ω_c
        assert roots_max < 0


def test_5_15_alone_is_not_enough_with_a_slow_observer_and_low_B_n() -> None:
    # found by hypothesis: an observer with B_n = 0 on a plant with B = 14 and ω_c at the
    # loop's own pole (B + A)/J is unstable although (5.15) holds
    p = dict(J=2.0, B=14.0, J_M=0.5, B_M=1.0, A=9.0)
    J_n_max, _ = stability_bound(**p)
    J_n, B_n, wc = 0.875 * J_n_max, 0.0, 23.0 / 2.0
    assert is_stable(**p, J_n=J_n, B_n=B_n)
    assert not is_stable(**p, J_n=J_n, B_n=B_n, dob_cutoff_rad_s=wc)
    assert not hurwitz(closed_loop_tf(**p, J_n=J_n, B_n=B_n, dob_cutoff_rad_s=wc)[1])
    assert is_stable(**p, J_n=J_n, B_n=B_n, dob_cutoff_rad_s=100 * wc)   # a fast one is fine
    # robust_stability finds it from a box of real values around it, and names a point
    # that really is unstable
    rs = robust_stability((1.5, 2.5), (10.0, 14.0), p["J_M"], p["B_M"], p["A"], J_n, B_n, wc)
    assert not rs.stable and 1.5 <= rs.J_worst <= 2.5 and 10.0 <= rs.B_worst <= 14.0
    den = closed_loop_tf(rs.J_worst, rs.B_worst, p["J_M"], p["B_M"], p["A"], J_n=J_n, B_n=B_n,
                         dob_cutoff_rad_s=wc)[1]
    assert not hurwitz(den)


@settings(max_examples=40, deadline=None)
@given(pos, pos, pos, pos, pos, st.floats(0.2, 0.999), st.floats(0.0, 0.999),
       st.floats(1.0, 20.0), st.floats(1.0, 20.0), st.sampled_from([0.01, 1.0, 30.0]))
def test_robust_stability_over_a_box_agrees_with_a_grid_of_roots(
        J: float, B: float, J_M: float, B_M: float, A: float, fj: float, fb: float,
        j_span: float, b_span: float, wc_scale: float) -> None:
    J_n_max, B_n_max = stability_bound(J, B, J_M, B_M, A)
    J_n, B_n, wc = fj * J_n_max, fb * B_n_max, wc_scale * (B + A) / J
    rs = robust_stability((J, j_span * J), (B, b_span * B), J_M, B_M, A, J_n, B_n, wc)
    if rs.stable:
        # stable on the edges ⇒ stable inside (edge theorem): no grid point may be unstable
        for Jr in np.linspace(J, j_span * J, 5):
            for Br in np.linspace(B, b_span * B, 5):
                den = closed_loop_tf(Jr, Br, J_M, B_M, A, J_n=J_n, B_n=B_n,
                                     dob_cutoff_rad_s=wc)[1]
                assert np.max(np.roots(den).real) < 1e-9 * np.max(np.abs(np.roots(den)))
    else:
        # the reported worst point is in the box and really unstable
        assert J <= rs.J_worst <= j_span * J and B <= rs.B_worst <= b_span * B
        den = closed_loop_tf(rs.J_worst, rs.B_worst, J_M, B_M, A, J_n=J_n, B_n=B_n,
                             dob_cutoff_rad_s=wc)[1]
        assert np.max(np.roots(den).real) > -1e-9 * np.max(np.abs(np.roots(den)))


def test_observer_cutoff_changes_the_B_n_bound_not_at_all() -> None:
    # the constant coefficient (B + A) B_M − A ΔB is shared: just beyond B_n_max the loop is
    # unstable for any cutoff
    _, B_n_max = stability_bound(**TABLE_5_1)
    for wc in (10.0, 200.0, 5000.0):
        den = closed_loop_tf(**TABLE_5_1, B_n=1.001 * B_n_max, dob_cutoff_rad_s=wc)[1]
        assert not hurwitz(den)


def test_finite_cutoff_tends_to_5_2() -> None:
    num, den = closed_loop_tf(**TABLE_5_1)
    w = np.logspace(-2, 1, 30)          # well below ω_c, where the error is A s/((B_M+A) ω_c)
    T = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    errs = []
    for wc in (1e3, 1e4, 1e5):
        ng, dg = closed_loop_tf(**TABLE_5_1, dob_cutoff_rad_s=wc)
        Tg = np.polyval(ng, 1j * w) / np.polyval(dg, 1j * w)
        errs.append(np.max(np.abs(Tg / T - 1)))
    # T_g/T − 1 = −A s/((J_M s + B_M + A)(s + ω_c)): the error falls as 1/ω_c
    assert errs[1] == pytest.approx(errs[0] / 10, rel=0.1)
    assert errs[2] == pytest.approx(errs[1] / 10, rel=0.1)


# ----------------------------------------------------------- parameter checks
@pytest.mark.parametrize("name, value", [
    ("J", 0.0), ("B", -0.1), ("J_M", math.nan), ("B_M", 0.0), ("A", -1.0), ("A", math.inf),
])
def test_bad_design_parameters_refused_naming_them(name: str, value: float) -> None:
    with pytest.raises(ParameterError) as exc:
        assist_metrics(**design(**{name: value}))
    assert exc.value.name == name
    with pytest.raises(ParameterError):
        stability_bound(**design(**{name: value}))


@pytest.mark.parametrize("name, value", [("J_n", 0.0), ("J_n", -0.02), ("B_n", -0.01),
                                         ("B_n", math.nan)])
def test_unstable_nominal_model_refused(name: str, value: float) -> None:
    # J_n ≤ 0 or B_n < 0: the nominal plant 1/(J_n s + B_n) has no stable meaning
    with pytest.raises(ParameterError) as exc:
        assist_metrics(**TABLE_5_1, **{name: value})
    assert exc.value.name == name
    with pytest.raises(ParameterError):
        is_stable(**TABLE_5_1, **dict(dict(J_n=0.02, B_n=0.1), **{name: value}))


def test_negative_time_refused() -> None:
    m = assist_metrics(**TABLE_5_1)
    with pytest.raises(ParameterError) as exc:
        velocity_step_response(m, np.array([0.0, -1.0]))
    assert exc.value.name == "t_s"


@given(B=pos, B_M=pos, A=pos)
@settings(max_examples=200, deadline=None)
def test_the_door_ratio_exceeds_1_exactly_when_B_M_exceeds_B(B: float, B_M: float, A: float) -> None:
    """door_ratio = B_M (B + A)/(B (B_M + A)) (the stopping torque of (5.6) over (5.5)'s at
    the same free speed), so door − 1 = A (B_M − B)/(B (B_M + A)): its sign is B_M − B's.
    Checked against the loop equations' stopping torque, not the formula re-typed."""
    from hfmcd.control.metrics import door_ratio

    stop = stopping_torque_from_5_4(J=1.0, B=B, J_M=1.0, B_M=B_M, A=A)
    ratio = -stop / (B * A / (B + A))
    assert door_ratio(B, B_M, A) == pytest.approx(ratio, rel=1e-9)
    if abs(B_M - B) > 1e-6 * max(B, B_M):       # away from equality, where round-off decides
        assert (door_ratio(B, B_M, A) > 1.0) == (B_M > B)


def test_the_door_ratio_refuses_non_positive_values_by_name() -> None:
    from hfmcd.control.metrics import door_ratio

    with pytest.raises(ParameterError, match="B_M"):
        door_ratio(0.5, 0.0, 10.0)
