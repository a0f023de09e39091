"""One-hand propulsion: synchronising coefficient K (6.1) and its latch (§6.3.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.control.discrete import DiscreteTF, first_order_lowpass
from hfmcd.control.onehand import OneHandConfig, OneHandPropulsion, OneHandState, sigmoid
from hfmcd.errors import ParameterError
from hfmcd.types import ChairModel

DT = 0.002
CHAIR = ChairModel()


def push(t: np.ndarray, t0: float, duration_s: float, peak_nm: float) -> np.ndarray:
    """One push: peak·sin²(π(t − t0)/T) on [t0, t0 + T]; its rate peaks at peak·π/T."""
    x = (t - t0) / duration_s
    return np.where((x >= 0) & (x <= 1), peak_nm * np.sin(np.pi * x) ** 2, 0.0)


# Pushes with the two kinds of rate trace of fig. 6.4 (the figure's numbers are lost in the
# text; §6.3.1's threshold τ̇_0 = 20 N·m/s separates them): a smooth push whose rate stays
# below the threshold, and a sharp one with the circled rate peak far above it.
def gentle(t: np.ndarray, t0: float) -> np.ndarray:
    return push(t, t0, 1.6, 8.0)          # rate peak 8π/1.6 = 15.7 N·m/s

def sharp(t: np.ndarray, t0: float) -> np.ndarray:
    return push(t, t0, 0.4, 15.0)         # rate peak 15π/0.4 = 118 N·m/s


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize("field, value", [
    ("dt", 0.0), ("beta_s_per_nm", -1.0), ("rate_threshold_nm_s", -5.0),
    ("rate_threshold_nm_s", math.nan), ("latch_level", 1.0), ("latch_level", 0.5),
    ("derivative_time_constant_s", 0.0), ("release_speed_rad_s", 0.0),
    ("release_torque_nm", -1.0), ("hand", "both"), ("method", "euler"),
    ("derivative_time_constant_s", 0.0005),   # rate-filter pole 2000 rad/s: dt too coarse
])
def test_bad_parameters_refused_naming_them(field: str, value: object) -> None:
    with pytest.raises(ParameterError) as exc:
        OneHandPropulsion(OneHandConfig(**{field: value}))
    # the dt bound of discrete.py names dt: the rate filter is too fast for this sample period
    expect = "dt" if field == "derivative_time_constant_s" and value == 0.0005 else field
    assert exc.value.name == expect


def test_sigmoid_is_stable_at_extremes() -> None:
    assert sigmoid(1000.0) == 1.0 and sigmoid(-1000.0) == 0.0
    assert sigmoid(0.0) == 0.5
    assert sigmoid(2.0) == pytest.approx(1 / (1 + math.exp(-2.0)), rel=1e-15)


# ---------------------------------------------------------------------- helpers
def run_block(block: OneHandPropulsion, tau_l: np.ndarray, tau_r: np.ndarray,
              omega: np.ndarray) -> dict[str, np.ndarray]:
    s = block.initial_state()
    cols: dict[str, list[float]] = {k: [] for k in ("K", "K_raw", "latched", "rate",
                                                     "ail", "air", "tl", "tr")}
    for tl, tr, w in zip(tau_l, tau_r, omega):
        s, o = block.step(s, float(tl), float(tr), float(w))
        for key, val in (("K", o.K), ("K_raw", o.K_raw), ("latched", o.latched),
                         ("rate", o.rate_nm_s), ("ail", o.assist_input_l_nm),
                         ("air", o.assist_input_r_nm), ("tl", o.torque_l_nm),
                         ("tr", o.torque_r_nm)):
            cols[key].append(val)
    return {k: np.asarray(v, dtype=float) for k, v in cols.items()}


def test_rate_filter_measures_the_push_rate() -> None:
    # the filtered derivative of a push follows its true rate within the lag of T_d = 0.02 s:
    # a sin² push's rate changes at most peak·2π²/T² per second, so a lag of T_d costs at most
    # that times T_d (plus Tustin's O(dt²) error, negligible at ω·dt = 0.1). The bounds are
    # derived for T_d = 0.02 s, so the filter is built with it (the default is 0.06 s).
    t = np.arange(0, 1.0, DT)
    tau = sharp(t, 0.1)
    out = run_block(OneHandPropulsion(OneHandConfig(derivative_time_constant_s=0.02)),
                    np.zeros_like(t), tau, np.zeros_like(t))
    true_rate = np.gradient(tau, DT)
    lag_bound = 15.0 * 2 * math.pi**2 / 0.4**2 * 0.02
    assert np.max(np.abs(out["rate"] - true_rate)) < lag_bound
    assert out["rate"].max() == pytest.approx(15 * math.pi / 0.4, rel=0.05)  # T_d·ω lag, 5 %


# ----------------------------------------------------------------------- latch
def test_gentle_pushes_never_latch_and_k_stays_small() -> None:
    t = np.arange(0, 6.0, DT)
    tau = gentle(t, 0.2) + gentle(t, 2.2) + gentle(t, 4.2)
    out = run_block(OneHandPropulsion(), np.zeros_like(t), tau, np.full_like(t, 1.0))
    assert not out["latched"].any()
    # rate ≤ 15.7 N·m/s < τ̇_0 = 20: K ≤ σ(15.7 − 20) = 0.013
    assert out["K"].max() <= sigmoid(1.0 * (8 * math.pi / 1.6 - 20.0)) + 1e-9
    assert out["K"].max() > 1e-3          # but the fuzzy division is continuous, not 0/1


def test_sharp_push_latches_and_holds_until_stopped_with_hand_off() -> None:
    t = np.arange(0, 8.0, DT)
    tau = sharp(t, 0.5)
    omega = np.where(t < 0.5, 0.0, np.where(t < 5.0, 2.0, 0.0))   # rolls, then stopped at 5 s
    tau = tau + np.where((t >= 3.0) & (t < 3.5), 0.5, 0.0)          # light touch while rolling
    tau = tau + np.where((t >= 4.8) & (t < 6.5), 10.0, 0.0)         # stops against a kerb
    block = OneHandPropulsion()
    out = run_block(block, np.zeros_like(t), tau, omega)
    i_latch = int(np.argmax(out["latched"]))
    # it latches on the rising edge, where the rate first makes K_raw ≥ 0.99
    assert out["K_raw"][i_latch] >= 0.99 > out["K_raw"][i_latch - 1]
    assert out["rate"][i_latch] >= 20.0 + math.log(0.99 / 0.01)
    assert 0.5 < t[i_latch] < 0.5 + 0.2                                # before the peak torque
    # held at 1 through the release of the push (K_raw → 0), the coast, the light touch and
    # the push against the kerb after the chair has stopped (τ held, ω = 0)
    hold = OneHandConfig().release_hold_s
    held = (t >= t[i_latch]) & (t < 6.5 + hold - 2 * DT)
    assert np.all(out["K"][held] == 1.0)
    assert out["K_raw"][held].min() < 1e-6
    # released only once stopped (|ω| ≤ 0.05) with the hand off (|τ| ≤ 1) for release_hold_s:
    # the condition holds from 6.5 s, so the hold's last tick is 6.5 s + hold − DT
    i_rel = int(np.flatnonzero((out["latched"] == 0) & (t > t[i_latch]))[0])
    assert t[i_rel] == pytest.approx(6.5 + hold - DT, abs=DT / 2)
    assert out["K"][i_rel] == pytest.approx(out["K_raw"][i_rel])
    assert not out["latched"][i_rel:].any()


def test_a_light_jab_from_rest_keeps_its_latch() -> None:
    """A 3 N·m jab (80 ms) at the start of a stroke from rest: the chair is still while
    the jab falls back under release_torque_nm (1 N·m) for ~40 ms before the stroke has
    built up. That dip is not "the wheelchair stops" (§6.3.1): K stays latched through it
    and through the stroke (released on that dip before release_hold_s existed)."""
    t = np.arange(0, 1.5, DT)
    u = np.clip((t - 0.2) / 0.08, 0.0, 1.0)
    jab = 3.0 * (1 - np.cos(2 * np.pi * u)) / 2
    stroke = 5.0 * (1 - np.cos(np.pi * np.clip((t - 0.2) / 0.4, 0.0, 1.0))) / 2
    omega = np.where(t < 0.35, 0.0, 1.0)          # the chair starts to roll after the jab
    out = run_block(OneHandPropulsion(), np.zeros_like(t), jab + stroke, omega)
    i_latch = int(np.argmax(out["latched"]))
    assert out["latched"][i_latch] and t[i_latch] < 0.3
    dip = (t > t[i_latch]) & (t < 0.35) & (jab + stroke <= 1.0)
    assert dip.any()                                 # the case is real: τ back under 1 N·m
    assert out["latched"][i_latch:].all()


def test_noise_alone_does_not_latch() -> None:
    """Hands off, the rim sensors' noise (0.2 N·m RMS per 2 ms sample, white, the
    simulator's): the filtered rate is 3.3 N·m/s RMS, the latch level τ̇_0 + ln(99)/β =
    24.6 N·m/s is 7.5 σ away. 100 s of it must not latch (seeded)."""
    t = np.arange(0, 100.0, DT)
    noise = np.random.default_rng(3).normal(0.0, 0.2, len(t))
    out = run_block(OneHandPropulsion(), np.zeros_like(t), noise, np.zeros_like(t))
    assert not out["latched"].any()
    assert 2.5 < float(np.std(out["rate"])) < 4.0    # the σ the argument rests on


def test_backward_push_is_the_mirror_image() -> None:
    t = np.arange(0, 1.5, DT)
    fwd = run_block(OneHandPropulsion(), np.zeros_like(t), sharp(t, 0.2), np.ones_like(t))
    bwd = run_block(OneHandPropulsion(), np.zeros_like(t), -sharp(t, 0.2), -np.ones_like(t))
    assert np.array_equal(fwd["K"], bwd["K"])
    assert np.array_equal(fwd["latched"], bwd["latched"])
    assert np.allclose(fwd["tl"], -bwd["tl"]) and np.allclose(fwd["ail"], -bwd["ail"])


def test_left_hand_is_the_mirror_of_the_right() -> None:
    t = np.arange(0, 1.5, DT)
    tau = sharp(t, 0.2)
    r = run_block(OneHandPropulsion(OneHandConfig(hand="right")), np.zeros_like(t), tau,
                  np.ones_like(t))
    left = run_block(OneHandPropulsion(OneHandConfig(hand="left")), tau, np.zeros_like(t),
                     np.ones_like(t))
    assert np.array_equal(r["K"], left["K"])
    assert np.array_equal(r["ail"], left["air"]) and np.array_equal(r["tl"], left["tr"])


def test_outputs_follow_the_coefficient() -> None:
    block = OneHandPropulsion()
    s = OneHandState(rate_filter=block.rate_filter.initial_state(), latched=True)
    s, o = block.step(s, 1.0, 9.0, 1.0)           # latched: K = 1
    assert o.K == 1.0
    assert (o.assist_input_l_nm, o.assist_input_r_nm) == (9.0, 9.0)
    assert (o.torque_l_nm, o.torque_r_nm) == (4.0, -4.0)      # ±K(τ_p − τ_o)/2, sum zero
    s = block.initial_state()
    s, o = block.step(s, 1.0, 0.0, 1.0)            # rim torque 0 on the pushed side: K ≈ 0
    assert o.K < 1e-6
    assert o.assist_input_l_nm == pytest.approx(1.0) and o.assist_input_r_nm == 0.0


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_gives_zero_and_holds_state(bad: float) -> None:
    block = OneHandPropulsion()
    s = OneHandState(rate_filter=(3.0,), latched=True, bad_input_count=0)
    for args in ((bad, 0.0, 0.0), (0.0, bad, 0.0), (0.0, 0.0, bad)):
        s2, o = block.step(s, *args)
        assert o.input_fault and o.K == 0.0
        assert (o.assist_input_l_nm, o.assist_input_r_nm, o.torque_l_nm, o.torque_r_nm) == (0,) * 4
        assert s2 == s._replace(bad_input_count=1)


# ------------------------------------------------------- closed loop with a chair
class Chair:
    """Forward and yaw channels of types.ChairModel, ZOH: J_θ ω̇ + B_θ ω = τ_l + τ_r for
    the mean wheel speed, J_yaw Δω̇ + B_yaw Δω = τ_r − τ_l for the difference."""

    def __init__(self) -> None:
        self.fwd = DiscreteTF(num=(1.0,), den=(CHAIR.J_theta, CHAIR.B_theta), dt=DT, method="zoh")
        self.yaw = DiscreteTF(num=(1.0,), den=(CHAIR.J_yaw, CHAIR.B_yaw), dt=DT, method="zoh")


def drive(tau_r: np.ndarray, t: np.ndarray, config: OneHandConfig | None = None
          ) -> dict[str, np.ndarray]:
    """Right-hand pushes through the block, a feedforward assist α/(τs + 1) per wheel
    (α = 1, τ = 0.2 s: a stand-in for (4.2)) and the chair; returns traces."""
    block = OneHandPropulsion(config)
    ff = first_order_lowpass(5.0, DT, "zoh", gain=1.0)
    chair = Chair()
    s = block.initial_state()
    sfl = sfr = ff.initial_state()
    sf, sy = chair.fwd.initial_state(), chair.yaw.initial_state()
    w_mean = dw = dtheta = 0.0
    trace: dict[str, list[float]] = {k: [] for k in ("K", "latched", "total_l", "total_r",
                                                     "psi", "psi_rate", "v")}
    for tr in tau_r:
        s, o = block.step(s, 0.0, float(tr), w_mean)
        sfl, al = ff.step(sfl, o.assist_input_l_nm)
        sfr, ar = ff.step(sfr, o.assist_input_r_nm)
        total_l = 0.0 + o.torque_l_nm + al          # human (none) + balancing + assist
        total_r = float(tr) + o.torque_r_nm + ar
        sf, w_mean = chair.fwd.step(sf, total_l + total_r)
        sy, dw = chair.yaw.step(sy, total_r - total_l)
        dtheta += dw * DT
        for key, val in (("K", o.K), ("latched", o.latched), ("total_l", total_l),
                         ("total_r", total_r),
                         ("psi", CHAIR.wheel_radius_m * dtheta / CHAIR.track_m),
                         ("psi_rate", CHAIR.wheel_radius_m * dw / CHAIR.track_m),
                         ("v", w_mean * CHAIR.wheel_radius_m)):
            trace[key].append(val)
    return {k: np.asarray(v, dtype=float) for k, v in trace.items()}


def test_straight_push_gives_near_equal_wheel_torques() -> None:
    t = np.arange(0, 4.0, DT)
    tau = sharp(t, 0.2) + sharp(t, 1.4) + sharp(t, 2.6)
    sync = drive(tau, t)
    never = drive(tau, t, OneHandConfig(rate_threshold_nm_s=1e5))   # K ≈ 0: no synchronising
    i_latch = int(np.argmax(sync["latched"]))
    assert sync["latched"][i_latch:].all()
    imbalance = sync["total_r"] - sync["total_l"]
    # before the latch (a few ticks of rising rate) the imbalance is a small share of the push
    assert np.max(np.abs(imbalance)) < 0.1 * np.max(np.abs(sync["total_r"]))
    # after it both wheels' assists take the same input, so what is left of the imbalance is
    # the memory of the left assist filter, which lagged before the latch: it decays exactly
    # as that filter's free response, by a = e^{−dt/0.2} a tick (1e-9 N·m for rounding)
    a = math.exp(-DT / 0.2)
    k = np.arange(len(t) - i_latch)
    assert np.allclose(imbalance[i_latch:], imbalance[i_latch] * a**k, rtol=0, atol=1e-9)
    # heading: the unsynchronised pushes spin the chair, the synchronised ones barely turn it
    assert abs(never["psi"][-1]) > math.radians(90)
    assert abs(sync["psi"][-1]) < 0.01 * abs(never["psi"][-1])
    # and the synchronised chair goes forward faster (both wheels assisted)
    assert sync["v"][-1] > never["v"][-1] > 0


def test_turning_intention_turns_then_sharp_push_goes_straight() -> None:
    # fig. 6.8: turn with a gentle one-hand push (about 100°: the default chair's yaw channel
    # is light, J_yaw/B_yaw = 4 s), let the turn die out, then go straight with one hand
    t = np.arange(0, 16.0, DT)
    tau = push(t, 0.2, 1.6, 2.5) + sharp(t, 10.0) + sharp(t, 11.5) + gentle(t, 13.0)
    tr = drive(tau, t)
    never = drive(tau, t, OneHandConfig(rate_threshold_nm_s=1e5))
    i_latch = int(np.argmax(tr["latched"]))
    assert 10.0 < t[i_latch] < 10.2 and tr["latched"][i_latch:].all()
    assert not tr["latched"][:i_latch].any()
    psi_turn = tr["psi"][i_latch]
    assert psi_turn > math.radians(60)                  # turned left (ψ positive to the left)
    # After the latch the yaw channel 1/(J_yaw s + B_yaw) only carries its residual rate and
    # the decaying assist-memory imbalance; its L1 gain is 1/B_yaw, so the heading can move
    # at most (r/track)(|Δω_latch| J_yaw/B_yaw + ∫|Δτ| dt / B_yaw) — the residual of the turn,
    # not the new pushes.
    r_over_track = CHAIR.wheel_radius_m / CHAIR.track_m
    dw0 = tr["psi_rate"][i_latch] / r_over_track
    imbalance = np.abs(tr["total_r"] - tr["total_l"])[i_latch:]
    bound = r_over_track * (abs(dw0) * CHAIR.J_yaw / CHAIR.B_yaw
                            + imbalance.sum() * DT / CHAIR.B_yaw)
    straight_turn = tr["psi"][-1] - psi_turn
    assert abs(straight_turn) <= bound
    # the same pushes unsynchronised would turn the chair more than ten times further
    assert never["psi"][-1] - never["psi"][i_latch] > 10 * bound
    # and the straight pushes still propel the chair
    assert tr["v"][int(13.5 / DT)] > tr["v"][i_latch]
