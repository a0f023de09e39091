"""The filtered least squares of hfmcd.commissioning.regression and the proposal's rules.

The plant here is the model itself, J θ̈ + B θ̇ = τ(t − δ) + d± − κ sgn(θ̇) τ, integrated
finely (0.25 ms) and sampled at 2 ms, so every departure of an estimate from the truth is
the estimator's: tolerances are argued from the discretisation, the quantisation or the
noise put in.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.commissioning.proposal import ProposalConfig, propose
from hfmcd.commissioning.regression import (
    AxisFit,
    FitError,
    fit_axis,
    newey_west,
    svf_coefficients,
    usable_rows,
)
from hfmcd.control.metrics import is_stable
from hfmcd.errors import ParameterError

DT = 0.002
SUB = 8                       # integration substeps per sample (0.25 ms)
TRUE = dict(J=9.0, B=1.0, d_forward=-3.0, d_backward=3.2, load_coupling=0.03)


def simulate(duration_s: float = 12.0, *, lag_s: float = 0.004, one_way: bool = False,
             J: float = TRUE["J"], B: float = TRUE["B"]) -> dict[str, np.ndarray]:
    """A relay on the speed (0.4..1.6 rad/s, out and back), the torque through a
    first-order motor lag; returns the sampled angle, applied and commanded torque, speed."""
    h = DT / SUB
    g = 1.0 - math.exp(-h / lag_s)
    th = w = applied = 0.0
    accel, direction = True, 1.0
    n = round(duration_s / DT)
    out = {k: np.empty(n) for k in ("angle", "applied", "command", "speed")}
    for k in range(n):
        if not one_way and k == n // 2:
            direction, accel = -1.0, True
        s = direction * w
        if s <= 0.4:
            accel = True
        elif s >= 1.6:
            accel = False
        cmd = 16.0 * (direction if accel else -direction)
        out["angle"][k], out["applied"][k], out["command"][k], out["speed"][k] = th, applied, cmd, w
        for _ in range(SUB):
            applied += (cmd - applied) * g
            sgn = 1.0 if w > 0 else (-1.0 if w < 0 else 0.0)
            d = TRUE["d_forward"] if w > 0 else (TRUE["d_backward"] if w < 0 else 0.0)
            tau = applied * (1.0 - TRUE["load_coupling"] * sgn)
            w += h * (tau + d - B * w) / J
            th += h * w
    return out


@pytest.fixture(scope="module")
def record() -> dict[str, np.ndarray]:
    return simulate()


def fit(rec, torque="applied", angle=None, **kw) -> AxisFit:
    a = rec["angle"] if angle is None else angle
    return fit_axis(a, rec[torque], rec["speed"], DT, min_speed=0.2, load_coupling=True, **kw)


def test_recovers_the_model_from_exact_samples(record) -> None:
    f = fit(record)
    # what is left is Tustin's warping of s at the excitation's frequencies,
    # (ω dt)²/12 ≈ 1e-4 at 5 rad/s, and the explicit substeps: 0.1 % covers both
    assert f.J == pytest.approx(TRUE["J"], rel=1e-3)
    assert f.B == pytest.approx(TRUE["B"], abs=0.01)
    assert f.d_forward_nm == pytest.approx(TRUE["d_forward"], abs=0.02)
    assert f.d_backward_nm == pytest.approx(TRUE["d_backward"], abs=0.02)
    assert f.load_coupling == pytest.approx(TRUE["load_coupling"], abs=1e-3)
    assert f.rolling_nm == pytest.approx(3.1, abs=0.02)
    assert f.offset_nm == pytest.approx(0.1, abs=0.02)
    assert abs(f.delay_s) < 0.5e-3          # the applied torque is not late


def test_estimates_the_lag_of_a_commanded_torque(record) -> None:
    # regressed on the command, the 4 ms current-loop lag plus the half period of the
    # command's hold (ZOH, 1 ms) show as δ; J and B are unchanged
    applied, command = fit(record), fit(record, torque="command")
    assert command.delay_s - applied.delay_s == pytest.approx(0.004 + DT / 2, abs=0.3e-3)
    assert command.J == pytest.approx(TRUE["J"], rel=2e-3)
    assert command.B == pytest.approx(TRUE["B"], abs=0.02)


def test_without_the_delay_term_the_lag_would_bias_the_damping(record) -> None:
    # the reason for δ in the model: ⟨θ⃛, θ̇⟩ = −⟨θ̈, θ̈⟩, so a lag moves B by ≈ J ω² δ
    fitted = fit(record, torque="command")
    a, t, v = record["angle"], record["command"], record["speed"]
    (f0, f1, f2) = svf_coefficients(20.0, DT)
    from scipy import signal
    use = usable_rows(v, 0.2, 250)
    fwd, bwd = (v > 0).astype(float), (v < 0).astype(float)
    phi = np.column_stack([signal.lfilter(*f2, a), signal.lfilter(*f1, a),
                           -signal.lfilter(*f0, fwd), -signal.lfilter(*f0, bwd),
                           signal.lfilter(*f0, (fwd - bwd) * t)])[use]
    b_no_delay = np.linalg.lstsq(phi, signal.lfilter(*f0, t)[use], rcond=None)[0][1]
    assert abs(b_no_delay - TRUE["B"]) > 10 * abs(fitted.B - TRUE["B"])


@pytest.mark.parametrize("phase", [0.0, 0.2, 0.4, 0.6, 0.8])
def test_quantised_encoder_angle_is_not_differenced(record, phase) -> None:
    # 4096 counts/rev: 1.5 mrad steps, which s² differencing would turn into ±380 rad/s²;
    # through the order-4 filter they cost J under 0.05 %. B is the weak one: where the
    # count rate passes a multiple of the sample rate (0.77 rad/s here) the quantisation
    # sawtooth aliases to low frequency and moves B by a few per cent, depending on the
    # counter's phase; that error is not white, but the Newey–West σ_B still covers it
    # within 3 σ at every phase (it sees the residual the beats leave)
    q = 2.0 * math.pi / 4096
    f = fit(record, angle=np.floor(record["angle"] / q + phase) * q)
    assert f.J == pytest.approx(TRUE["J"], rel=5e-4)
    assert abs(f.B - TRUE["B"]) < 3.0 * f.B_std
    assert f.B_std < 0.05 * TRUE["B"]


def test_confidence_interval_matches_the_spread_over_noise_draws(record) -> None:
    # white torque-measurement noise of 0.3 N·m per sample, 24 draws: the Newey–West
    # standard error must describe the estimates' actual spread (within a factor 1.6:
    # the sample std of 24 values is itself uncertain by ±15 % at 1 σ)
    rng = np.random.default_rng(5)
    js, bs, sj, sb = [], [], [], []
    for _ in range(24):
        noisy = dict(record, applied=record["applied"] + 0.3 * rng.standard_normal(record["applied"].size))
        f = fit(noisy)
        js.append(f.J), bs.append(f.B), sj.append(f.J_std), sb.append(f.B_std)
    for est, std in ((js, sj), (bs, sb)):
        ratio = np.std(est, ddof=1) / np.mean(std)
        assert 1 / 1.6 < ratio < 1.6, ratio


def test_one_direction_only_leaves_the_other_constant_unknown() -> None:
    rec = simulate(duration_s=6.0, one_way=True)
    f = fit_axis(rec["angle"], rec["applied"], rec["speed"], DT, min_speed=0.2)
    assert math.isnan(f.d_backward_nm) and math.isnan(f.rolling_nm)
    assert f.load_coupling == 0.0
    # κ not fitted: one direction folds 1 − κ into the torque's gain, J/(1 − κ)
    assert f.J == pytest.approx(TRUE["J"] / (1.0 - TRUE["load_coupling"]), rel=2e-3)


def test_too_few_moving_samples_is_a_fit_error(record) -> None:
    with pytest.raises(FitError, match="usable samples"):
        fit_axis(record["angle"][:400], record["applied"][:400], record["speed"][:400], DT,
                 min_speed=0.2)


def test_no_excitation_is_a_fit_error() -> None:
    n = 4000
    speed = np.full(n, 1.0)
    with pytest.raises(FitError):
        fit_axis(np.arange(n) * DT, np.full(n, 1.0), speed, DT, min_speed=0.2)


def test_bad_inputs_name_the_parameter(record) -> None:
    with pytest.raises(ParameterError):
        fit_axis(record["angle"], record["applied"][:-1], record["speed"], DT, min_speed=0.2)
    bad = record["applied"].copy()
    bad[10] = math.nan
    with pytest.raises(ParameterError):
        fit_axis(record["angle"], bad, record["speed"], DT, min_speed=0.2)
    with pytest.raises(ParameterError) as e:
        svf_coefficients(300.0, DT)
    assert e.value.name == "bandwidth_rad_s"
    with pytest.raises(ParameterError) as e:
        svf_coefficients(20.0, DT, order=2)
    assert e.value.name == "order"


def test_state_variable_filter_differentiates_a_smooth_signal() -> None:
    from scipy import signal
    t = np.arange(20000) * DT
    x = np.sin(1.3 * t)
    (f0, f1, f2) = svf_coefficients(20.0, DT)
    # sF x − F ẋ and s²F x − F ẍ vanish once the start-up transient has gone
    fx1 = signal.lfilter(*f1, x) - signal.lfilter(*f0, 1.3 * np.cos(1.3 * t))
    fx2 = signal.lfilter(*f2, x) - signal.lfilter(*f0, -1.69 * np.sin(1.3 * t))
    # tail only: Tustin's derivative at ω dt = 0.0026 is exact to (ω dt)²/12 ≈ 6e-7
    assert np.max(np.abs(fx1[5000:])) < 1e-4
    assert np.max(np.abs(fx2[5000:])) < 1e-4


def test_newey_west_equals_the_bartlett_weighted_lag_sum() -> None:
    rng = np.random.default_rng(1)
    phi, e = rng.standard_normal((700, 4)), rng.standard_normal(700)
    u = phi * e[:, None]
    lag = 37
    direct = u.T @ u
    for l in range(1, lag + 1):
        g = u[l:].T @ u[:-l]
        direct += (1 - l / (lag + 1)) * (g + g.T)
    assert np.allclose(newey_west(phi, e, lag), direct, rtol=1e-12, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(newey_west(phi, e, lag)) >= -1e-9)


def test_usable_rows_wait_for_the_filters_to_forget_a_stop() -> None:
    speed = np.array([0.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.5, 0.5, 0.5, 0.5])
    assert usable_rows(speed, 0.2, 2).tolist() == [
        False, False, False, True, True, False, False, False, True, True]


# -- the proposal ---------------------------------------------------------------------------
def axis(J: float, J_std: float, B: float, B_std: float) -> AxisFit:
    return AxisFit(J, B, -3.0, 3.0, 0.0, 0.0, J_std, B_std, 3.0, 0.0, 0.1, 1000, np.zeros((6, 6)))


def test_proposal_sits_below_the_estimates_by_two_sigma_and_ten_percent() -> None:
    p = propose(axis(10.0, 0.1, 1.0, 0.05), axis(4.0, 0.01, 1.2, 0.05))
    assert p.J_n == pytest.approx(0.9 * (10.0 - 0.2) / 2)
    assert p.B_n == pytest.approx(0.9 * (1.0 - 0.1) / 2)
    assert p.parameters == {"chair.J_theta": 10.0, "chair.B_theta": 1.0,
                            "sensorless.J_n": p.J_n, "sensorless.B_n": p.B_n,
                            "chair.J_yaw": 4.0, "chair.B_yaw": 1.2}
    assert p.J_box == pytest.approx((4.9, 5.1)) and p.B_box == pytest.approx((0.45, 0.55))
    assert p.stable and p.metrics.stable and p.worst_case.stable and p.robust.stable
    # the metrics are the design's at the estimate: τ_b' = J/(B + A) per wheel
    assert p.metrics.tau_b_prime_s == pytest.approx(5.0 / (0.5 + 10.0))


@pytest.mark.parametrize(("J", "J_std", "B", "B_std"), [
    (6.5, 0.05, 1.0, 0.02), (13.7, 0.2, 0.6, 0.3), (9.0, 0.5, 2.0, 1.5), (4.0, 0.0, 0.1, 0.0)])
def test_proposal_is_on_the_stable_side_of_5_15(J, J_std, B, B_std) -> None:
    # J_n, B_n never exceed the real per-wheel values anywhere in the confidence box, so
    # (5.15) holds for every plant in it
    p = propose(axis(J, J_std, B, B_std), None)
    assert p.J_n < p.J_box[0] and p.B_n <= max(p.B_box[0], 0.0)
    c = ProposalConfig()
    assert is_stable(p.J_box[0], p.B_box[0], c.J_M, c.B_M, c.A, p.J_n, p.B_n)


def test_proposal_far_below_an_uncertain_damping_with_a_slow_observer_is_flagged() -> None:
    # B = 4 ± 1.5: B_n = 0.45 per wheel against a real 1.25–2.75; with a 1 rad/s observer
    # filter the third-order loop loses stability inside the box though (5.15) holds
    cfg = ProposalConfig(dob_cutoff_rad_s=1.0, A=10.0, J_M=0.1, B_M=0.01)
    p = propose(axis(9.0, 0.1, 4.0, 1.5), None, cfg)
    assert p.metrics.stable and p.worst_case.stable
    assert not p.robust.stable and not p.stable


def test_unphysical_estimates_are_not_proposed_from() -> None:
    with pytest.raises(ParameterError) as e:
        propose(axis(1.0, 0.6, 1.0, 0.1), None)
    assert e.value.name == "J_theta"
    with pytest.raises(ParameterError) as e:
        propose(axis(9.0, 0.1, -0.2, 0.1), None)
    assert e.value.name == "B_theta"
    with pytest.raises(ParameterError) as e:
        propose(axis(9.0, 0.1, 1.0, 0.1), axis(-1.0, 0.1, 1.0, 0.1))
    assert e.value.name == "J_yaw"
    with pytest.raises(ParameterError) as e:
        ProposalConfig(margin=1.0)
    assert e.value.name == "margin"
