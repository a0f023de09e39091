"""Torque-sensorless power assist (fig. 5.7) in a discrete closed loop, against (5.2)–(5.17).

The loop is built here from the real pieces: the plant 1/(J s + B) discretised exactly for a
held torque (ZOH), the per-wheel disturbance observer of hfmcd.estimation, and the assist.
Per tick k (the order the core runs them in):

    τ_k       = assist(d̂_k, ω_k)                     motor torque for the coming period
    ω_{k+1}   = a ω_k + b (τ_k + d_k)                 a = e^{−B dt/J}, b = (1 − a)/B
    d̂_{k+1}   = observer(τ_k, ω_{k+1})               (its docstring: exact for held inputs)

Two kinds of deviation from the continuous (5.2), each argued where it is used:

- the observer's cut-off ω_c: the continuous loop with the filter ω_c/(s + ω_c) is
  metrics.closed_loop_tf(..., dob_cutoff_rad_s=ω_c) =: T_g, and T_g/T − 1 =
  −A s/((J_M s + B_M + A)(s + ω_c)); its size is computed from the formula, not measured;
- sampling: against T_g, the discrete loop adds the hold of the human torque and of the
  command (half a sample) and the observer's one-sample inversion, 1.5 samples in all. A
  delay δ moves a frequency response by at most ωδ relative, and a time response by at most
  δ·max|ẏ|; so the sampling allowance is 1.5·dt in both.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hfmcd.control.metrics import (
    assist_metrics,
    closed_loop_tf,
    is_stable,
    jerk_step_response,
    stability_bound,
)
from hfmcd.control.sensorless import (
    DEFAULT_M_GRAVITY_NM,
    SensorlessAssist,
    SensorlessAssistConfig,
    SensorlessState,
    gravity_gain_nm,
)
from hfmcd.errors import ParameterError
from hfmcd.estimation.disturbance_observer import DisturbanceObserver, DisturbanceObserverState
from hfmcd.types import ChairModel

T51 = dict(J=0.024, B=0.1, J_M=0.005, B_M=0.001, A=1.0)   # Table 5.1 (normalised)
DELAY_SAMPLES = 1.5                                        # module docstring


def table_config(dt: float, cutoff: float, **kw: float) -> SensorlessAssistConfig:
    """Table 5.1 design; real plant known exactly; no gravity; no target-velocity clamp."""
    base = dict(dt=dt, J_M=T51["J_M"], B_M=T51["B_M"], A=T51["A"], J_n=T51["J"], B_n=T51["B"],
                J_real_min=T51["J"], J_real_max=T51["J"], B_real_min=T51["B"],
                B_real_max=T51["B"], dob_cutoff_rad_s=cutoff, M_gravity_nm=0.0,
                v_imp_max_rad_s=1e9)
    base.update(kw)
    return SensorlessAssistConfig(**base)  # type: ignore[arg-type]


class Fig57:
    """Plant + observer + assist, stepped as in the module docstring.

    The observer is built with (J_n, B_n) — by default the config's, which is how the core
    builds it; the sweep of fig. 5.18 passes others (the config's J_n, B_n only serve its
    validation). ``assist=False`` runs the same plant and observer with no motor torque.
    """

    def __init__(self, J: float, B: float, config: SensorlessAssistConfig,
                 J_n: float | None = None, B_n: float | None = None, assist: bool = True,
                 M_true_nm: float = 0.0) -> None:
        dt = config.dt
        self.a = math.exp(-B * dt / J)
        self.b = -math.expm1(-B * dt / J) / B
        obs = config.observer_parameters()
        obs.update({k: v for k, v in (("J_n", J_n), ("B_n", B_n)) if v is not None})
        self.obs = DisturbanceObserver(**obs)
        self.block = SensorlessAssist(config)
        self.assist = assist
        self.M_true = M_true_nm
        self.dt = dt

    def run(self, d_human: np.ndarray, v_ref: float = 0.0, slope_rad: float = 0.0,
            slope_told_rad: float | None = None) -> dict[str, np.ndarray]:
        """Velocity ω_0..ω_n, torque τ_0..τ_{n−1}, estimate d̂_0..d̂_{n−1}."""
        told = slope_rad if slope_told_rad is None else slope_told_rad
        d_grav = -self.M_true * math.sin(slope_rad)           # (5.16), uphill positive
        w, d_hat = 0.0, 0.0
        so = self.obs.initial_state()
        sa = self.block.initial_state()
        ws, us, dhs = [0.0], [], []
        for dk in d_human:
            if self.assist:
                sa, o = self.block.step(sa, d_hat, w, v_ref, told)
                u = o.torque_nm
            else:
                u = 0.0
            us.append(u)
            dhs.append(d_hat)
            w = self.a * w + self.b * (u + float(dk) + d_grav)
            so, d_hat = self.obs.step(so, u, w)
            ws.append(w)
        return {"w": np.asarray(ws), "u": np.asarray(us), "d_hat": np.asarray(dhs)}

    def _F(self, x: np.ndarray, d: float) -> np.ndarray:
        w, eta, d_hat, f = (float(v) for v in x)
        sa, o = self.block.step(SensorlessState(f, 0), d_hat, w)
        u = o.torque_nm
        w1 = self.a * w + self.b * (u + d)
        so, d_hat1 = self.obs.step(DisturbanceObserverState(eta, d_hat, 0), u, w1)
        return np.array([w1, so.eta, d_hat1, sa.filter_state])

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, Γ) of the loop x' = Φ x + Γ d, x = (ω, η, d̂, assist filter), probed through
        the real step functions (exact: the loop is linear while the clamp is idle)."""
        Phi = np.column_stack([self._F(e, 0.0) for e in np.eye(4)])
        return Phi, self._F(np.zeros(4), 1.0)

    def frequency_response(self, w_rad_s: np.ndarray) -> np.ndarray:
        Phi, Gam = self.matrices()
        eye = np.eye(4)
        return np.array([np.linalg.solve(np.exp(1j * w * self.dt) * eye - Phi, Gam)[0]
                         for w in w_rad_s])


# ============================================================ construction
@pytest.mark.parametrize("field, value", [
    ("dt", 0.0), ("J_M", 0.0), ("B_M", -0.1), ("A", 0.0), ("A", math.nan),
    ("J_n", 0.0), ("J_n", -4.6), ("B_n", -0.1), ("B_n", math.inf),
    ("J_real_min", 0.0), ("B_real_max", -1.0), ("dob_cutoff_rad_s", 0.0),
    ("M_gravity_nm", -1.0), ("M_gravity_nm", math.inf), ("v_imp_max_rad_s", 0.0),
    ("method", "euler"),
])
def test_bad_parameters_refused_naming_them(field: str, value: object) -> None:
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(**{field: value})  # type: ignore[arg-type]
    assert exc.value.name == field
    assert repr(value) in str(exc.value)


def test_unstable_nominal_model_refused() -> None:
    # J_n ≤ 0 or B_n < 0 puts the nominal plant's pole −B_n/J_n at or beyond the origin
    for kw in (dict(J_n=-1.0), dict(B_n=-0.5), dict(J_n=0.0)):
        with pytest.raises(ParameterError) as exc:
            SensorlessAssistConfig(**kw)  # type: ignore[arg-type]
        assert exc.value.name in kw


def test_J_n_beyond_5_15_refused_with_the_bound_in_the_message() -> None:
    cfg = SensorlessAssistConfig()
    J_n_max, B_n_max = stability_bound(cfg.J_real_min, cfg.B_real_min, cfg.J_M, cfg.B_M, cfg.A)
    SensorlessAssistConfig(J_n=0.999 * J_n_max)             # just inside: accepted
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(J_n=J_n_max)
    assert exc.value.name == "J_n" and f"{J_n_max:.6g}" in str(exc.value)
    assert "(5.15)" in str(exc.value)
    SensorlessAssistConfig(B_n=0.999 * B_n_max)
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(B_n=1.001 * B_n_max)
    assert exc.value.name == "B_n" and f"{B_n_max:.6g}" in str(exc.value)


def test_the_bound_is_checked_against_the_lightest_real_chair() -> None:
    # a nominal 100 kg model on a chair whose lightest rider gives J = 3.0 kg·m² per wheel:
    # (5.15) allows J_n < 3 + (3·0.16 + 10.5·1.5)/10 = 4.623, so J_n = 4.6 passes, and a real
    # minimum of 2.9 kg·m² does not
    SensorlessAssistConfig(J_real_min=3.0)
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(J_real_min=2.9)
    assert exc.value.name == "J_n"


def test_real_ranges_must_be_ordered() -> None:
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(J_real_max=4.0)        # below J_real_min = 4.6
    assert exc.value.name == "J_real_max"
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(B_real_max=0.4)
    assert exc.value.name == "B_real_max"


def test_too_low_B_n_for_a_slow_observer_refused() -> None:
    # metrics: with ΔB < 0 a slow observer filter can destabilise the third-order loop inside
    # the (5.15) rectangle (the hypothesis-found case there, as a config)
    kw = dict(dt=0.002, J_M=0.5, B_M=1.0, A=9.0, J_n=0.875 * 3.5, B_n=0.0, J_real_min=2.0,
              J_real_max=3.0, B_real_min=14.0, B_real_max=14.0, dob_cutoff_rad_s=11.5)
    with pytest.raises(ParameterError) as exc:
        SensorlessAssistConfig(**kw)  # type: ignore[arg-type]
    assert exc.value.name == "B_n" and "unstable at real J = 2" in str(exc.value)
    SensorlessAssistConfig(**dict(kw, dob_cutoff_rad_s=200.0))   # a faster observer is fine


def test_dt_too_coarse_for_the_target_impedance_refused() -> None:
    # pole B_M/J_M = 100 rad/s: discrete.py refuses dt·100 > 0.5
    with pytest.raises(ParameterError) as exc:
        SensorlessAssist(SensorlessAssistConfig(J_M=0.0016, B_M=0.16, dt=0.01))
    assert exc.value.name == "dt"


def test_config_type_checked() -> None:
    with pytest.raises(ParameterError) as exc:
        SensorlessAssist({"A": 1.0})  # type: ignore[arg-type]
    assert exc.value.name == "config"


def test_for_chair_scales_the_defaults() -> None:
    assert SensorlessAssistConfig.for_chair(ChairModel()) == SensorlessAssistConfig()
    heavy = SensorlessAssistConfig.for_chair(ChairModel(J_theta=12.0, wheel_radius_m=0.3))
    m_default = assist_metrics(4.6, 0.5, 1.5, 0.16, 10.0)
    m_heavy = assist_metrics(6.0, 0.5, heavy.J_M, heavy.B_M, heavy.A)
    assert m_heavy.assist_ratio_dc == pytest.approx(m_default.assist_ratio_dc)
    assert heavy.M_gravity_nm == pytest.approx(gravity_gain_nm(6.0, 0.3))


# ====================================================== (5.2) step and frequency
DT_FINE, CUTOFF_FINE = 1e-4, 2000.0     # ω_c·dt = 0.2; ω_c is 44× the loop pole (B+A)/J


def test_step_response_matches_5_2() -> None:
    loop = Fig57(T51["J"], T51["B"], table_config(DT_FINE, CUTOFF_FINE))
    n = int(2.0 / DT_FINE)
    y = loop.run(np.ones(n))["w"]
    t = np.arange(n + 1) * DT_FINE
    _, y_52 = signal.step(closed_loop_tf(**T51), T=t)
    g_tf = closed_loop_tf(**T51, dob_cutoff_rad_s=CUTOFF_FINE)
    _, y_g = signal.step(g_tf, T=t)
    _, ydot_g = signal.impulse(g_tf, T=t)
    tol = np.max(np.abs(y_g - y_52)) + DELAY_SAMPLES * DT_FINE * np.max(np.abs(ydot_g))
    err = np.max(np.abs(y - y_52))
    assert err <= tol
    # and the two parts of the argument are of the sizes claimed (neither dwarfs the error)
    assert err / np.max(y_52) < 5e-4


def test_frequency_response_matches_5_2() -> None:
    loop = Fig57(T51["J"], T51["B"], table_config(DT_FINE, CUTOFF_FINE))
    w = np.logspace(-2, np.log10(300.0), 50)          # up past (B_M + A)/J_M = 200 rad/s
    H = loop.frequency_response(w)
    num, den = closed_loop_tf(**T51)
    T = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    ng, dg = closed_loop_tf(**T51, dob_cutoff_rad_s=CUTOFF_FINE)
    Tg = np.polyval(ng, 1j * w) / np.polyval(dg, 1j * w)
    # the cut-off deviation is the closed form of the module docstring
    s = 1j * w
    assert Tg / T - 1 == pytest.approx(-T51["A"] * s / ((T51["J_M"] * s + T51["B_M"] + T51["A"])
                                                        * (s + CUTOFF_FINE)), rel=1e-9)
    tol = np.abs(Tg - T) + DELAY_SAMPLES * w * DT_FINE * np.abs(Tg)
    assert np.all(np.abs(H - T) <= tol)
    # low frequencies, where both deviations vanish: (5.2) to 1e-4
    low = w < 0.1
    assert np.max(np.abs(H[low] / T[low] - 1)) < 1e-4


def test_jerk_peak_and_jerk_match_5_11() -> None:
    cfg = table_config(DT_FINE, CUTOFF_FINE)
    loop = Fig57(T51["J"], T51["B"], cfg)
    n = int(0.5 / DT_FINE)
    y = loop.run(np.ones(n))["w"]
    m = assist_metrics(**T51)
    acc = np.diff(y) / DT_FINE
    # Peak: the acceleration step at the onset is (5.11)'s δ(t) weight K'τ_h/(τ_b'τ_l) = 1/J.
    # In the first sample the observer has not seen the push, so the motor gives nothing and
    # the held step moves ω by (1 − e^{−x})/B, x = B dt/J: the mean acceleration over it is
    # (1/J)(1 − x/2 + …), so (5.11) holds to x/2 = 2e-4.
    x = T51["B"] * DT_FINE / T51["J"]
    assert acc[0] == pytest.approx(m.jerk_peak * -math.expm1(-x) / x, rel=1e-12)
    assert acc[0] == pytest.approx(m.jerk_peak, rel=x / 2 * 1.01)
    # Smooth part: the second difference after the observer's transient (10/ω_c), against
    # (5.11); tolerance: the cut-off's deviation (T_g's jerk against (5.11), from scipy) plus
    # 1.5 samples of delay times the largest jerk slope of T_g
    jerk = np.diff(acc) / DT_FINE
    t = (np.arange(jerk.size) + 1) * DT_FINE
    num_g, den_g = closed_loop_tf(**T51, dob_cutoff_rad_s=CUTOFF_FINE)
    _, rem = np.polydiv(np.polymul(num_g, [1.0, 0.0]), den_g)
    _, j_g = signal.impulse((rem, den_g), T=t)
    j_511 = jerk_step_response(m, t)
    after = t >= 10.0 / CUTOFF_FINE
    slope_g = np.max(np.abs(np.gradient(j_g, DT_FINE)[after]))
    tol = np.max(np.abs(j_g - j_511)[after]) + DELAY_SAMPLES * DT_FINE * slope_g
    assert np.max(np.abs(jerk - j_511)[after]) <= tol
    assert tol < 0.05 * np.max(np.abs(j_511))       # a meaningful comparison: within 5 %


# ========================================================== fig. 5.9, strokes
def zoh_ss(tf: tuple, dt: float) -> tuple:
    """ZOH equivalent of a continuous transfer function, in state space for dlsim (the
    transfer-function form of a strictly proper ZOH result carries a 1e-17 leading
    numerator coefficient that scipy warns about)."""
    A, B, C, D = signal.tf2ss(*tf)
    return signal.cont2discrete((A, B, C, D), dt, method="zoh")


def test_fig_5_9_velocity_with_and_without_control_for_the_same_strokes() -> None:
    dt, cutoff = 1e-3, 200.0
    cfg = table_config(dt, cutoff)
    t = np.arange(0, 3.0, dt)
    d = np.zeros_like(t)
    for t0 in (0.2, 1.2, 2.2):                        # three strokes of 0.4 s
        x = (t - t0) / 0.4
        d += np.where((x >= 0) & (x <= 1), 0.05 * np.sin(np.pi * x) ** 2, 0.0)
    with_c = Fig57(T51["J"], T51["B"], cfg).run(d)
    without = Fig57(T51["J"], T51["B"], cfg, assist=False).run(d)
    # (a) the observed disturbances are the same strokes in both runs: with an exact model
    # the observer gives d̂ = Q d whatever the motor does (to rounding)
    assert np.allclose(with_c["d_hat"], without["d_hat"], rtol=0, atol=1e-9 * d.max())
    # (b) the velocities are not: compare each run with its continuous prediction, sampled
    # for the held strokes — the bare plant exactly, the loop as T_g within 1.5 samples
    # (dlsim's y[k] is ω_k, which the held d_{k−1} produced)
    bare = signal.dlsim(zoh_ss(([1.0], [T51["J"], T51["B"]]), dt), d)[1][:, 0]
    assert np.allclose(without["w"][:-1], bare, rtol=1e-9, atol=1e-12)
    pred = signal.dlsim(zoh_ss(closed_loop_tf(**T51, dob_cutoff_rad_s=cutoff), dt), d)[1][:, 0]
    delay_tol = DELAY_SAMPLES * dt * np.max(np.abs(np.diff(pred))) / dt
    assert np.max(np.abs(with_c["w"][:-1] - pred)) <= delay_tol
    # the ratio of the velocity ranges is the predicted one, within that same allowance
    ratio = np.max(with_c["w"]) / np.max(without["w"])
    assert ratio == pytest.approx(np.max(pred) / np.max(bare), rel=delay_tol / np.max(pred))
    assert ratio > 1.5                                 # the assist speeds up the same strokes


# ================================================= two degrees of freedom (5.6)
def test_stopping_force_and_door_ratio_reproduced_in_a_discrete_simulation() -> None:
    # r = 1 through the gain A, (5.4); constant human torque h; steady state after 60 s
    # (12 τ_l: the slowest pole's residue is e^{−12} = 6e-6 of the step)
    dt, cutoff = 1e-3, 200.0
    cfg = table_config(dt, cutoff)
    n = int(60.0 / dt)
    free = Fig57(T51["J"], T51["B"], cfg).run(np.zeros(n), v_ref=1.0)["w"][-1]
    m = assist_metrics(**T51)
    assert free == pytest.approx(T51["A"] / (T51["B"] + T51["A"]), rel=1e-4)
    h = -0.0005                                        # a push against the motion
    pushed = Fig57(T51["J"], T51["B"], cfg).run(np.full(n, h), v_ref=1.0)["w"][-1]
    stop = h * free / (free - pushed)                  # linear: the torque giving ω = 0
    assert -stop == pytest.approx(m.stopping_force_ratio, rel=5e-4)          # 3 digits
    door = T51["B"] * free                             # torque the bare door needs (5.5)
    assert -stop / door == pytest.approx(m.door_ratio, rel=5e-4)
    # the text's 0.01/(1 + 0.01) is not what Table 5.1's B_M = 0.001 gives
    assert abs(-stop - 0.01 / 1.01) > 5 * abs(-stop - 0.001 / 1.001)


# =========================================================== fig. 5.18 sweep
def _s_poles(loop: Fig57) -> np.ndarray:
    z = np.linalg.eigvals(loop.matrices()[0])
    z = z[np.abs(z) > 1e-6]                     # the observer's held-sample state maps to z ≈ 0
    return np.log(z.astype(complex)) / loop.dt


def test_fig_5_18_sweep_discrete_loop_stable_iff_5_15() -> None:
    J, B = T51["J"], T51["B"]
    cfg = table_config(DT_FINE, CUTOFF_FINE)
    J_n_max, B_n_max = stability_bound(**T51)
    dc = {}
    for J_n in np.linspace(0.01, 0.05, 9):
        for B_n in np.linspace(0.01, 0.13, 13):
            loop = Fig57(J, B, cfg, J_n=J_n, B_n=B_n)
            Phi, Gam = loop.matrices()
            rho = np.max(np.abs(np.linalg.eigvals(Phi)))
            # grid points are ≥ 1 % from the bound, where discrete and (5.15) agree (they
            # differ by ~1e-5 relative, from sampling)
            assert min(abs(J_n / J_n_max - 1), abs(B_n / B_n_max - 1)) > 0.01
            stable = is_stable(**T51, J_n=J_n, B_n=B_n)
            assert (rho < 1) == stable
            # the construction check agrees: the same nominal values are refused or not
            try:
                table_config(DT_FINE, CUTOFF_FINE, J_n=J_n, B_n=B_n)
                accepted = True
            except ParameterError as exc:
                accepted = False
                assert exc.name in ("J_n", "B_n")
            assert accepted == stable
            if stable:
                # DC gain of the discrete loop = (5.15) at s = 0 exactly (ZOH, Tustin and the
                # observer's inversion all keep DC)
                gain = np.linalg.solve(np.eye(4) - Phi, Gam)[0]
                num, den = closed_loop_tf(**T51, J_n=J_n, B_n=B_n)
                assert gain == pytest.approx(np.polyval(num, 0) / np.polyval(den, 0), rel=1e-7)
                dc[(J_n, B_n)] = gain
    # "small ΔB decreases the assisting torque": at each J_n the DC gain grows with B_n
    for J_n in {k[0] for k in dc}:
        gains = [dc[k] for k in sorted(dc) if k[0] == J_n]
        assert all(np.diff(gains) > 0)


def test_fig_5_18_large_J_n_is_oscillatory_small_J_n_slow() -> None:
    # ζ of the least-damped poles falls as J_n rises towards its bound (the s-coefficient of
    # (5.15) shrinks); with J_n small the loop is overdamped and its slowest pole is slower
    J, B = T51["J"], T51["B"]
    cfg = table_config(DT_FINE, CUTOFF_FINE)
    J_n_max, _ = stability_bound(**T51)
    zetas, slowest = [], []
    for J_n in np.linspace(0.012, J + 0.99 * (J_n_max - J), 8):
        s = _s_poles(Fig57(J, B, cfg, J_n=J_n, B_n=B))
        loop_poles = s[np.abs(s) < 0.5 * CUTOFF_FINE]      # not the observer's own pole
        zetas.append(np.min(-loop_poles.real / np.abs(loop_poles)))
        slowest.append(np.min(np.abs(loop_poles)))
    assert zetas[-1] < 0.1 and zetas[0] == 1.0             # near the bound: barely damped
    assert all(np.diff(zetas) <= 0)
    assert all(np.diff(slowest) > 0)                       # "small ΔJ makes the response slow"


# ================================================ gravity compensation (5.17)
CHAIR_J, CHAIR_B = 4.6, 0.5
SLOPE = math.radians(0.25)       # small enough that no clamp acts (linear comparison)


def chair_run(slope_rad: float, told_rad: float | None, assist: bool = True,
              M_est_nm: float = DEFAULT_M_GRAVITY_NM, seconds: float = 70.0) -> float:
    cfg = SensorlessAssistConfig(M_gravity_nm=M_est_nm)
    loop = Fig57(CHAIR_J, CHAIR_B, cfg, assist=assist, M_true_nm=DEFAULT_M_GRAVITY_NM)
    n = int(seconds / cfg.dt)
    return float(loop.run(np.zeros(n), slope_rad=slope_rad, slope_told_rad=told_rad)["w"][-1])


@pytest.mark.parametrize("slope", [SLOPE, -SLOPE], ids=["roll-back uphill", "downhill"])
def test_gravity_is_damped_not_amplified_with_compensation(slope: float) -> None:
    # Steady roll speed with no push after 70 s (7.5 τ_l, residue e^{−7.5} = 6e-4; 1e-3 rel).
    G = -DEFAULT_M_GRAVITY_NM * math.sin(slope)                   # gravity torque per wheel
    bare = chair_run(slope, None, assist=False)
    assert bare == pytest.approx(G / CHAIR_B, rel=1e-3)
    comp = chair_run(slope, slope)
    assert comp == pytest.approx(G / (CHAIR_B + 10.0), rel=1e-3)  # damped by B/(B + A)
    assert abs(comp) < 0.1 * abs(bare)
    uncomp = chair_run(slope, 0.0)                                # slope not told: amplified
    m = assist_metrics(CHAIR_J, CHAIR_B, 1.5, 0.16, 10.0)
    assert uncomp == pytest.approx(m.K_prime * G, rel=1e-3)
    assert abs(uncomp) > 2.5 * abs(bare)


def test_mass_underestimate_amplifies_only_beyond_B_M_over_B() -> None:
    # steady roll ω = (G + (A/B_M)(G − Ĝ))/(B + A); it exceeds the bare G/B exactly when the
    # estimate Ĝ = (1 − ε)G has ε > B_M/B = 0.32
    G = -DEFAULT_M_GRAVITY_NM * math.sin(SLOPE)
    bare = G / CHAIR_B
    for eps in (0.2, 0.45):
        w = chair_run(SLOPE, SLOPE, M_est_nm=(1 - eps) * DEFAULT_M_GRAVITY_NM)
        assert w == pytest.approx((G + (10.0 / 0.16) * eps * G) / 10.5, rel=1e-3)
        assert (abs(w) > abs(bare)) == (eps > 0.16 / 0.5)


# ===================================================== clamp, faults, start
def test_target_velocity_clamp_without_windup() -> None:
    block = SensorlessAssist()
    vmax = block.config.v_imp_max_rad_s
    s = block.initial_state()
    for _ in range(2000):                               # 4 s of a hard 40 N·m push
        s, o = block.step(s, 40.0, 0.0)
    assert o.v_imp_rad_s == vmax and o.v_imp_limited
    # push released: Tustin's memory of the last input b1·40 still holds v_imp at the clamp
    # for one tick; from the next it decays from the clamp with the impedance's own pole,
    # v = a·v_max — no excess stored beyond the clamp (an unclamped filter would sit at
    # 40/B_M = 250 rad/s)
    s, o = block.step(s, 0.0, 0.0)
    assert o.v_imp_rad_s == vmax
    s, o = block.step(s, 0.0, 0.0)
    a = -block.impedance.den_z[1]
    assert not o.v_imp_limited
    assert o.v_imp_rad_s == pytest.approx(a * vmax, rel=1e-12)


@pytest.mark.parametrize("arg", range(4))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_zero_torque_and_holds_state(arg: int, bad: float) -> None:
    block = SensorlessAssist()
    s = SensorlessState(1.25, 2)
    args = [3.0, 1.0, 0.0, 0.0]
    args[arg] = bad
    s2, o = block.step(s, *args)
    assert o.torque_nm == 0.0 and o.input_fault
    assert s2 == SensorlessState(1.25, 3)


def test_bumpless_start_on_a_rolling_chair() -> None:
    block = SensorlessAssist()
    s = block.initial_state(omega_rad_s=2.0)
    s, o = block.step(s, 0.0, 2.0)
    assert o.torque_nm == pytest.approx(0.0, abs=1e-12)
    assert o.v_imp_rad_s == 2.0
    with pytest.raises(ParameterError):
        block.initial_state(math.nan)


def test_gravity_compensation_signs() -> None:
    # uphill (φ > 0): gravity torque −M sin φ < 0 is removed, so the human estimate is
    # d̂ + M sin φ (DESIGN.md section 1: on an uphill slope d_θ < 0)
    block = SensorlessAssist()
    _, o = block.step(block.initial_state(), -10.0, 0.0, slope_rad=0.1)
    assert o.gravity_torque_nm == pytest.approx(-DEFAULT_M_GRAVITY_NM * math.sin(0.1))
    assert o.d_human_nm == pytest.approx(-10.0 + DEFAULT_M_GRAVITY_NM * math.sin(0.1))


def test_a_velocity_reference_is_available_in_the_block_and_runs_the_loop() -> None:
    """(5.4): u = A (v_imp + r − ω); the configured r is the block's reference_rad_s. At
    rest with no disturbance the torque is A r."""
    cfg = SensorlessAssistConfig(v_ref_rad_s=1.5)
    block = SensorlessAssist(cfg)
    assert block.reference_rad_s == 1.5
    _, o = block.step(block.initial_state(), 0.0, 0.0, block.reference_rad_s)
    assert o.torque_nm == pytest.approx(cfg.A * 1.5, rel=1e-12)
    assert SensorlessAssist().reference_rad_s == 0.0          # default: pure assist


def test_a_velocity_reference_is_refused_where_the_chair_would_be_harder_to_stop() -> None:
    """B_M > B makes the door ratio of (5.5)-(5.6) exceed 1: with a reference running the
    chair, a rider would need more torque to stop it than an uncontrolled chair at the same
    speed (B_M = 1, B = 0.5, A = 10: 1.91×). Refused by name, with the figure; the same
    design without a reference is accepted (the design report warns)."""
    with pytest.raises(ParameterError, match=r"v_ref_rad_s.*1\.91×"):
        SensorlessAssistConfig(B_M=1.0, v_ref_rad_s=1.0)
    SensorlessAssistConfig(B_M=1.0)
    with pytest.raises(ParameterError, match="v_ref_rad_s"):
        SensorlessAssistConfig(v_ref_rad_s=math.nan)
    with pytest.raises(ParameterError, match="v_ref_rad_s"):
        SensorlessAssistConfig(v_ref_rad_s=100.0)                 # beyond v_imp_max


def test_the_velocity_reference_parameter_reaches_the_block() -> None:
    from hfmcd.params.mapping import core_config, default_params

    cfg = core_config(default_params().with_changes({"sensorless.v_ref_rad_s": 0.5}))
    assert cfg.sensorless.v_ref_rad_s == 0.5
    with pytest.raises(ParameterError, match="v_ref_rad_s"):
        core_config(default_params().with_changes({"sensorless.v_ref_rad_s": 0.5,
                                                   "sensorless.B_M": 1.0}))
