"""The dissertation's claims reproduced on the simulator, the core in closed loop: ONE table.

    .venv/bin/python bench/accuracy.py [--quick]

Each row runs an experiment of :mod:`hfmcd.sim.experiments` (the same runs the tests in
tests/integration/test_closed_loop_*.py assert on) and prints the project's figure beside
the reference behaviour, with a verdict: "yes" (reproduced), "partly" or "NO" — a NO is a
finding, explained in docs/accuracy.md. ``--quick`` leaves out the two slowest experiments
(Table 5.1's stopping force, τ_l = 192 s of simulated settling; the 60 s bias drift).
Takes about a minute of CPU.
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hfmcd.estimation import Situation  # noqa: E402
from hfmcd.sim import experiments as ex  # noqa: E402
from hfmcd.types import AssistMode  # noqa: E402

WIDTHS = (26, 34, 58, 7)
deg = math.degrees


def mm(x: float) -> str:
    return f"{1e3 * x:.1f} mm/s"


def rows(quick: bool):
    """(claim, reference behaviour, project figure, verdict), one experiment at a time."""
    # -- chapter 3 ---------------------------------------------------------------------
    lo = ex.low_speed_velocity(256)
    hi = ex.low_speed_velocity(4096)
    yield ("velocity at 0.05-0.3 m/s, fig. 3.10",
           "observer fast and not noisy; encoder difference noisy and delayed",
           f"256 cpr: observer {mm(lo.observer_rms_m_s)} RMS, 1-period difference "
           f"{mm(lo.fd1_rms_m_s)} (ratio {lo.observer_rms_m_s / lo.fd1_rms_m_s:.4f}), "
           f"10-period {mm(lo.fd10_rms_m_s)} ({lo.observer_rms_m_s / lo.fd10_rms_m_s:.3f}); "
           f"app. B speed observers {mm(lo.speed_observer_rms_m_s)}. 4096 cpr: observer "
           f"{mm(hi.observer_rms_m_s)}, 1-period {mm(hi.fd1_rms_m_s)} "
           f"({hi.observer_rms_m_s / hi.fd1_rms_m_s:.3f})",
           "yes")
    imp = [ex.gyro_impulse(s) for s in ("level", "slope", "wheelie")]
    yield ("pitch after gyro impulse, figs. 3.11-3.12",
           "observer recovers (level, slope, wheelie); gyro integration never recovers",
           f"2 rad/s x 50 ms ({deg(imp[0].impulse_rad):.1f} deg): back within 0.5 deg after "
           + ", ".join(f"{r.recovery_s:.2f} s ({r.situation})" for r in imp)
           + f"; peak error {deg(max(r.peak_error_rad for r in imp)):.1f} deg; integration "
           f"off by {deg(min(r.integration_error_rad for r in imp)):.1f}-"
           f"{deg(max(r.integration_error_rad for r in imp)):.1f} deg at +3 s. Safety: the "
           f"fault latches ESTOP in {sum(r.estop for r in imp)} of 3 runs",
           "yes")
    if not quick:
        d = ex.gyro_bias_drift()
        yield ("pitch under gyro bias drift",
               "observer corrects drift with the accelerometer; integration drifts",
               f"bias 0 -> {d.drift_rad_s} rad/s over {d.duration_s:.0f} s, moving: peak "
               f"error {deg(d.peak_error_rad):.2f} deg (closed-form response "
               f"{deg(d.closed_form_rad):.2f} deg); integration {deg(d.integration_error_rad):.0f} deg",
               "yes")
    roll = ex.rollback_trace(True)
    cs = ex.classification(roll, "slope", Situation.SLOPE)
    cw = ex.classification(ex.wheelie_trace(), "wheelie", Situation.WHEELIE)
    yield ("slope vs wheelie, fig. 3.14",
           "d_theta steady on a slope, not in a wheelie: the two are told apart",
           f"after 1.5 s of settling: 1:20 ramp {100 * cs.accuracy:.1f} % right "
           f"({cs.of_interest * 0.002:.0f} s on the slope), wheelie {100 * cw.accuracy:.1f} % "
           f"({cw.of_interest * 0.002:.1f} s in the wheelie)",
           "yes" if min(cs.accuracy, cw.accuracy) >= 0.99 else "NO")
    # -- chapter 4 ---------------------------------------------------------------------
    on = ex.rollback(roll, True)
    off = ex.rollback(ex.rollback_trace(False, 25.0), False)
    yield ("forward attenuation, uphill, no rider torque, fig. 4.9",
           "rolls back slowly at gravity/(B + B_d); not held (no stiffness)",
           f"1:20 ramp, B + B_d = 21: steady roll-back {on.rollback_m_s:.3f} m/s against "
           f"(gravity + rolling)/(B + B_d) = {on.disturbance_ref_m_s:.3f} m/s (gravity alone "
           f"{on.gravity_ref_m_s:.3f}); reached ~30 s after the last push (nominal model "
           f"decays with J_n/B_n = 9.2 s; held nearly still ~10 s first). Without: "
           f"{off.fastest_m_s:.2f} m/s, downhill-overspeed stop",
           "yes")
    tips = [(p, ex.tipover(p, True), ex.tipover(p, False)) for p in (10.0, 12.0, 15.0)]
    yield ("tip-over protection, hard push on 1:20, fig. 4.11",
           "protection lowers the pitch peak; with a suitable beta no tipping",
           "; ".join(f"{p:.0f} N m: peak {w.peak_pitch_rad:.3f} rad with{' (ESTOP)' if w.estop else ''}"
                     f" / {wo.peak_pitch_rad:.3f} without{' (ESTOP)' if wo.estop else ''}"
                     for p, w, wo in tips)
           + " (0.40 = on the anti-tip wheels; balance point 0.20)",
           "partly")
    lat = [ex.lateral(t) for t in ("none", "force", "position")]
    yield ("lateral rejection, 1:20 camber, figs. 4.19-4.22",
           "without control the chair turns; with it the wheel-angle difference stays small",
           "heading change over 10 m: " + ", ".join(
               f"{r.lateral_type} {deg(r.heading_change_rad):.1f} deg"
               f"{' (SAFE_STOP)' if r.safe_stop else ''}" for r in lat)
           + "; force type's offset = (tau + dt) d_lat/B_yaw, B_yaw = 1",
           "partly")
    # -- chapter 5 ---------------------------------------------------------------------
    st = [ex.sensorless_strokes(d) for d in ("default", "table5.1")]
    yield ("sensorless assist, same strokes, fig. 5.9",
           "velocity with control almost twice that without",
           "; ".join(f"{r.design} (K'B = {r.dc_assist_ratio:.0f}): mean {r.mean_with_m_s:.2f} vs "
                     f"{r.mean_without_m_s:.2f} m/s (x{r.mean_with_m_s / r.mean_without_m_s:.2f}), "
                     f"peak x{r.peak_with_m_s / r.peak_without_m_s:.2f}" for r in st),
           "yes")
    sf = [ex.stopping_force("default")] + ([] if quick else [ex.stopping_force("table5.1")])
    yield ("stopping force (5.6), fig. 5.11 (block-level: the core has no v_ref)",
           "A B_M/(B_M + A) per unit reference; almost 1/100 of the door's",
           "; ".join(f"{r.design}: {r.stop_per_ref_measured:.5f} vs {r.stop_per_ref_formula:.5f}, "
                     f"door ratio 1/{1 / r.door_ratio_measured:.1f} vs 1/{1 / r.door_ratio_formula:.1f}"
                     for r in sf),
           "yes")
    jk = [ex.jerk_step(d) for d in ("default", "table5.1")]
    yield ("jerk peak (5.11)",
           "jerk peak K' tau_h/(tau_b' tau_l) = 1/J: the bare wheel's, not K' times it",
           "; ".join(f"{r.design}: {r.assisted:.2f} (rad/s^3)/(N m), bare {r.unassisted:.2f}, "
                     f"model with observer {r.model_observer:.2f}, (5.8) {r.model_5_8:.2f}, "
                     f"amplifier same DC gain {r.amplifier:.0f}" for r in jk)
           + " (4 N m push rising over 0.1 s)",
           "yes")
    pts = [ex.modelling_error(j, b) for j in (0.42, 1.0, 1.3, 2.08) for b in (0.1, 1.0, 1.3)]
    nominal = next(p for p in pts if p.J_n == 4.6 and p.B_n == 0.5)
    yield ("modelling error J_n, B_n, fig. 5.18",
           "nominal > real: stability weakens (unstable beyond (5.15)); < real: less assist",
           "mean speed / nominal's: " + ", ".join(
               f"({p.J_n / 4.6:.2f} J, {p.B_n / 0.5:.1f} B) "
               + ("refused (5.15)" if p.refused else f"x{p.mean_m_s / nominal.mean_m_s:.2f}")
               for p in pts),
           "yes")
    # -- chapter 6 ---------------------------------------------------------------------
    oh = ex.one_hand(AssistMode.ONE_HAND)
    quiet = ex.one_hand(AssistMode.ONE_HAND, rim_noise_nm=0.05)
    conv = ex.one_hand(AssistMode.CONVENTIONAL)
    yield ("one-hand course, figs. 6.8-6.9",
           "turn (heading 0 -> ~0.7 rad / 90 deg), then straight (K latched)",
           f"default rims (0.2 N m noise): K latches on noise at {oh.latched_at_s:.1f} s, "
           f"turn {deg(oh.turn_heading_rad):.0f} deg, straight drift "
           f"{deg(oh.straight_drift_rad):.0f} deg over {oh.straight_m:.1f} m. Quiet rims "
           f"(0.05): turn {deg(quiet.turn_heading_rad):.0f} deg, drift "
           f"{deg(quiet.straight_drift_rad):.1f} deg over {quiet.straight_m:.1f} m. "
           f"CONVENTIONAL: drift {deg(conv.straight_drift_rad):.0f} deg",
           "NO")


def print_table(table) -> None:
    heads = ("claim", "reference behaviour", "project figure", "repro.")
    line = "+".join("-" * (w + 2) for w in WIDTHS)
    print(line)
    print("|".join(f" {h:<{w}} " for h, w in zip(heads, WIDTHS)))
    print(line)
    for row in table:
        cells = [textwrap.wrap(c, w) or [""] for c, w in zip(row, WIDTHS)]
        for k in range(max(len(c) for c in cells)):
            print("|".join(f" {(c[k] if k < len(c) else ''):<{w}} " for c, w in zip(cells, WIDTHS)))
        print(line)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="leave out the two slowest rows")
    args = ap.parse_args(argv)
    print_table(list(rows(args.quick)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
