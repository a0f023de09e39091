"""Cost of one ``core.step`` against a naive numpy/filterpy baseline of the same math, in one run.

    .venv/bin/python bench/core.py [--seconds S] [--repeat R]

Configuration: the defaults with SENSORLESS assist, the force-type lateral rejection and
tip-over protection (4.7) on — the heaviest path through the core (observer, two speed
observers, gyro bias, two reaction torque observers, classifier, two sensorless assists,
lateral observer, (4.7), safety, limiter).

Inputs: S seconds of the 'level' scenario (strokes, then coasting) in closed loop with the
simulator, recorded once; both contenders then replay the same TickInputs open loop from
their initial state. Timing: the MINIMUM over R interleaved repeats of a whole replay,
per step (the run least disturbed by the machine, the usual timeit convention).

Baseline ("the same math, written naively"): the operational observer as a filterpy
``KalmanFilter`` (predict + update per tick, F, B, H, Q, R from the core's
OperationalStateObserver: A_d, B_d, C, Q_d, R; the feed-through D u taken off the
measurement, P started at the steady posterior so that its gain is the steady one), the two
reaction torque observers, the two sensorless assists, the lateral observer and (4.7) as
numpy matrix products and numpy functions per tick. What is not that math — encoder
unwrapping, the appendix B speed observers, the gyro bias, the classifier, safety and the
limiter — is the core's own blocks in both, so the ratio compares whole ticks. The bench
checks that the baseline computes the same estimate and torques and prints the largest
difference (float noise: the Kalman filter's covariance is recomputed every tick).

Goal (issue 3): one step under 100 µs on this 2-core machine, and faster than the baseline.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import timeit
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hfmcd.control.impedance import FirstOrderZOH  # noqa: E402
from hfmcd.core import Core, CoreConfig  # noqa: E402
from hfmcd.estimation import OperationalEstimate, counts_to_rad  # noqa: E402
from hfmcd.params.mapping import core_config, default_params  # noqa: E402
from hfmcd.safety import SafetyInputs, advance_staleness  # noqa: E402
from hfmcd.safety.inputs import NEVER_SEEN  # noqa: E402
from hfmcd.sim.closedloop import run_closed_loop  # noqa: E402
from hfmcd.sim.scenarios import scenario  # noqa: E402
from hfmcd.types import NODE_COUNT, AssistMode, MotorMode, SafetyState, TickInput  # noqa: E402

MODE = AssistMode.SENSORLESS


def bench_config() -> CoreConfig:
    """Defaults: lateral.type 1 (force), tipover.enabled true; SENSORLESS is the request."""
    p = default_params()
    assert p["lateral.type"] == 1 and p["tipover.enabled"]
    return core_config(p)


class NumpyBaseline:
    """The SENSORLESS path of ``Core.step`` with its numeric blocks written naively."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.recorded_safety_inputs: list | None = None   # set to [] to keep them
        obs = core.observer
        self.kf_template = (obs.A_d, obs.B_d, obs.C, obs.Q_d, obs.R, obs.P_post)
        self.D = obs.D
        dob = core.dob                    # d̂ = η + [−(1−a), k_f]·[τ, ω]; η' = a d̂ − k_f p ω
        a, kf, p = dob.a, dob.k_f, dob.p
        self.dob_A = np.array([[a]])
        self.dob_B = np.array([[-a * (1.0 - a), a * kf - kf * p]])
        self.dob_C = np.array([[1.0]])
        self.dob_D = np.array([[-(1.0 - a), kf]])
        sl = core.sensorless
        self.imp_b = np.array(sl.impedance.num_z)
        self.imp_a = np.array(sl.impedance.den_z)
        self.A = sl.config.A
        self.M = sl.config.M_gravity_nm
        self.vmax = sl.config.v_imp_max_rad_s
        lat = core.lateral
        zoh = FirstOrderZOH.of(lat.config.J_n, lat.config.B_n, lat.dt)
        self.lat_a, self.lat_inv_b = zoh.a, 1.0 / zoh.b
        self.q_b = np.array(lat.q.num_z)
        self.q_a = np.array(lat.q.den_z)
        self.lat_max = lat.config.max_torque_nm
        tip = core.tipover.config
        self.tip = (tip.alpha_max, tip.beta_s, tip.phi0_rad, tip.guard_band_rad)

    def initial_state(self) -> dict:
        c = self.core
        return dict(enc_l=c.unwrap.initial_state(), enc_r=c.unwrap.initial_state(),
                    speed_l=c.speed.initial_state(), speed_r=c.speed.initial_state(),
                    bias=c.gyro_bias.initial_state(), kf=None,
                    dob=[np.zeros((1, 1)), np.zeros((1, 1))], sit=c.situation.initial_state(),
                    imp=[np.zeros(1), np.zeros(1)], lat_prev=0.0, lat_q=np.zeros(1),
                    safety=c.safety.initial_state(), limiter=c.limiter.initial_state(),
                    stale=(NEVER_SEEN,) * NODE_COUNT, last=(0.0, 0.0, 0.0, False),
                    mode=AssistMode.OFF)

    def _new_kf(self, theta0: float) -> KalmanFilter:
        a_d, b_d, c, q_d, r, p = self.kf_template
        kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=1)
        kf.F, kf.B, kf.H, kf.Q, kf.R, kf.P = a_d, b_d, c, q_d, r, p.copy()
        kf.x = np.array([[0.0], [0.0], [theta0], [0.0], [0.0], [0.0]])
        return kf

    def _reset(self, s: dict, om_l: float, om_r: float) -> None:
        """The core's _reset_controllers for this path: v_imp = ω (clamped), lateral at 0."""
        s["imp"] = [np.clip(np.array([om]), -self.vmax, self.vmax) for om in (om_l, om_r)]
        s["lat_prev"], s["lat_q"] = 0.0, np.zeros(1)

    def _sensorless(self, s: dict, i: int, d_hat: float, omega: float, slope: float) -> float:
        d_h = d_hat + self.M * np.sin(slope)                    # (5.16), (5.17)
        v = np.clip(self.imp_b[0] * d_h + s["imp"][i], -self.vmax, self.vmax)
        s["imp"][i] = self.imp_b[1] * d_h - self.imp_a[1] * v
        return float(self.A * (v[0] - omega))

    def _tip_factor(self, phi: float, phi_dot: float) -> float:
        alpha_max, beta, phi0, guard = self.tip
        m = phi0 - phi
        if m <= 0.0:
            return 0.0
        x = -beta * phi_dot / np.maximum(m, guard)             # (4.7), guarded
        alpha = alpha_max if x >= 0.0 else alpha_max * np.exp(x)
        if m < guard:
            alpha *= m / guard
        return float(alpha / alpha_max)

    def step(self, s: dict, t: TickInput) -> tuple[dict, tuple]:
        c = self.core
        last_l, last_r, last_lat, last_limited = s["last"]
        tq_l, tq_r = t.motor_torque_l_nm, t.motor_torque_r_nm
        rim_l, rim_r = t.rim_torque_l_nm, t.rim_torque_r_nm
        s["enc_l"], _ = c.unwrap.step(s["enc_l"], t.encoder_count_l)
        s["enc_r"], _ = c.unwrap.step(s["enc_r"], t.encoder_count_r)
        n_l, n_r = s["enc_l"].unwrapped, s["enc_r"].unwrapped
        s["speed_l"], w_l = c.speed.step(s["speed_l"], n_l, tq_l + rim_l)
        s["speed_r"], w_r = c.speed.step(s["speed_r"], n_r, tq_r + rim_r)
        th_l, th_r = counts_to_rad(n_l, c.counts_per_rev), counts_to_rad(n_r, c.counts_per_rev)
        y_theta = 0.5 * (th_l + th_r)
        s["bias"], bias = c.gyro_bias.step(s["bias"], n_l, n_r, t.pitch_rate_rad_s, True)
        if s["kf"] is None:
            s["kf"] = self._new_kf(y_theta)
        kf = s["kf"]
        u = tq_l + tq_r + rim_l + rim_r
        z = np.array([[y_theta], [t.pitch_rate_rad_s - bias], [t.accel_x_m_s2]]) - self.D * u
        kf.predict(u=np.array([[u]]))
        kf.update(z)
        x = kf.x[:, 0]
        est = OperationalEstimate(x[0], c.r * x[0], x[1], x[2], x[3], x[4], x[5],
                                  *kf.y[:, 0])
        om_l, om_r = w_l - x[1], w_r - x[1]
        d = []
        for i, (tq, om) in enumerate(((tq_l, om_l), (tq_r, om_r))):
            uu = np.array([[tq], [om]])
            d.append(float((self.dob_C @ s["dob"][i] + self.dob_D @ uu)[0, 0]))
            s["dob"][i] = self.dob_A @ s["dob"][i] + self.dob_B @ uu
        s["sit"], situation = c.situation.step(s["sit"], est)
        slope = s["sit"].slope_rad
        if t.request.assist_mode != s["mode"]:
            self._reset(s, om_l, om_r)
        tip = self._tip_factor(x[3], x[1])
        sl_l = self._sensorless(s, 0, d[0], om_l, slope) * tip
        sl_r = self._sensorless(s, 1, d[1], om_r, slope) * tip
        rate = om_r - om_l
        raw = (rate - self.lat_a * s["lat_prev"]) * self.lat_inv_b - (last_lat + rim_r - rim_l)
        y = self.q_b[0] * raw + s["lat_q"]
        s["lat_q"], s["lat_prev"] = self.q_b[1] * raw - self.q_a[1] * y, rate
        tau = -float(np.clip(y, -self.lat_max, self.lat_max)[0])
        la_l, la_r = -0.5 * tau, 0.5 * tau
        req_l, req_r = sl_l + la_l, sl_r + la_r
        s["stale"] = advance_staleness(s["stale"], t.valid)
        inputs = SafetyInputs.from_tick(
            t, s["stale"], speed_m_s=est.velocity_m_s, pitch_rad=x[3], pitch_rate_rad_s=x[1],
            slope_rad=slope, rider_torque_est_nm=d[0] + d[1] + c._gravity_nm * np.sin(slope),
            torque_limited=last_limited)
        if self.recorded_safety_inputs is not None:
            self.recorded_safety_inputs.append((inputs, t.tick))
        s["safety"], decision = c.safety.update(s["safety"], inputs, t.tick)
        torque_mode = decision.motor_mode == MotorMode.TORQUE
        scale = decision.assist_scale if torque_mode else 0.0
        s["limiter"], (out_l, out_r), limited = c.limiter.step(s["limiter"], req_l, req_r, scale)
        if not torque_mode:
            out_l = out_r = 0.0
            s["limiter"] = c.limiter.initial_state()
        s["last"] = (out_l, out_r, (out_r - out_l) if torque_mode else 0.0, limited)
        s["mode"] = t.request.assist_mode
        if not torque_mode and decision.state != SafetyState.SAFE_STOP:
            self._reset(s, om_l, om_r)
        return s, (out_l, out_r, x[0], x[1], x[3], x[4], x[5], d[0], d[1], sl_l, sl_r,
                   la_l, la_r, tip, int(situation), int(decision.state))


def core_row(out) -> tuple:
    e, c = out.estimate, out.contributions
    return (out.torque_l_nm, out.torque_r_nm, e.theta_dot_rad_s, e.pitch_rate_rad_s,
            e.pitch_rad, e.d_theta_nm, e.d_phi_nm, e.d_hat_l_nm, e.d_hat_r_nm,
            c.sensorless_l_nm, c.sensorless_r_nm, c.lateral_l_nm, c.lateral_r_nm,
            c.tipover_factor, int(e.situation), int(out.safety.state))


FIELDS = ("torque_l", "torque_r", "theta_dot", "phi_dot", "phi", "d_theta", "d_phi",
          "d_hat_l", "d_hat_r", "sensorless_l", "sensorless_r", "lateral_l", "lateral_r",
          "tip_factor", "situation", "safety_state")


def replay(step, state, inputs) -> list:
    rows = []
    for ti in inputs:
        state, out = step(state, ti)
        rows.append(out)
    return rows


def per_step_us(fns, n: int, repeat: int) -> list[tuple[float, float]]:
    """(min, median) µs per step of each callable (one call replays all n inputs),
    repeats interleaved so that both see the same machine load."""
    runs: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            runs[k].append(timeit.timeit(fn, number=1))
    return [(min(r) * 1e6 / n, statistics.median(r) * 1e6 / n) for r in runs]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds replayed")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)

    cfg = bench_config()
    core = Core(cfg)
    inputs = [s.tick_input for s in run_closed_loop(scenario("level"), cfg, MODE,
                                                   duration_s=args.seconds)]
    n = len(inputs)
    assert all(all(ti.valid) for ti in inputs), "the bench path assumes every node valid"
    base = NumpyBaseline(core)

    ours = replay(core.step, core.initial_state(), inputs)
    base.recorded_safety_inputs = []
    theirs = replay(base.step, base.initial_state(), inputs)
    safety_inputs, base.recorded_safety_inputs = base.recorded_safety_inputs, None
    a = np.array([core_row(o) for o in ours], dtype=float)
    b = np.array(theirs, dtype=float)
    diff = np.abs(a - b).max(axis=0)
    active = int(np.sum(a[:, -1] == int(SafetyState.ACTIVE)))

    def safety_only() -> None:
        st = core.safety.initial_state()
        for si, tick in safety_inputs:
            st, _ = core.safety.update(st, si, tick)

    (c_min, c_med), (b_min, b_med), (s_min, s_med) = per_step_us(
        (lambda: replay(core.step, core.initial_state(), inputs),
         lambda: replay(base.step, base.initial_state(), inputs), safety_only), n, args.repeat)

    print(f"core.step, SENSORLESS + force-type lateral + tip-over (4.7), dt = {cfg.dt} s")
    print(f"inputs: {n} ticks of 'level' ({args.seconds:g} s), {active} of them ACTIVE; "
          f"min/median of {args.repeat} interleaved replays")
    print(f"{'':34s}{'min µs':>10s}{'median µs':>12s}")
    print(f"{'core.step (unrolled floats)':34s}{c_min:10.1f}{c_med:12.1f}")
    print(f"{'baseline (filterpy KF + numpy)':34s}{b_min:10.1f}{b_med:12.1f}")
    print(f"{'  of which SafetyMonitor.update':34s}{s_min:10.1f}{s_med:12.1f}"
          f"   ({100 * s_min / c_min:.0f} % of core.step; the same block in both)")
    print(f"ratio baseline / core: {b_min / c_min:.2f} (> 1: the core is faster); "
          f"goal < 100 µs: {'met' if c_min < 100.0 else 'NOT met'} ({c_min:.1f} µs)")
    print("same results — largest |core − baseline| over all ticks:")
    for name, d in zip(FIELDS, diff):
        print(f"  {name:14s} {d:.3g}")
    worst = float(diff[:-2].max())
    print(f"largest float difference {worst:.3g}; situation and safety state "
          f"{'identical' if diff[-2:].max() == 0 else 'DIFFER'}")
    return 0 if worst < 1e-6 and diff[-2:].max() == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
