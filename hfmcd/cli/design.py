"""`hfmcd design [--config FILE] [--plot FILE.png]`: the numbers a tuner decides by.

For a parameter set (the defaults, or a YAML file as for ``hfmcd run``):

* the torque-sensorless assist per wheel (chapter 5) on the chair's own J, B per wheel
  (J_theta/2, B_theta/2, docs/architecture.md): K', τ_b', τ_l, τ_h of (5.8), the jerk peak
  of (5.11) and its ratio to a plain amplifier's, the stopping-force ratio (5.6) and the
  door ratio, and the (5.15) bound on the observer's nominal J_n, B_n;
* robust stability under the modelling errors of (5.15): with the observer filter
  ω_c/(s + ω_c) (metrics.robust_stability, exact over a box of real J, B), a table of
  nominal (J_n, B_n) against every real chair in a box — which nominal values stay stable
  for all of them — and the verdict for the configured values. The box is, by default,
  the one the daemon validates (sensorless.J_real_min … J_real_max, B_real_min …
  B_real_max: the lightest and heaviest rider the chair is set up for, the smoothest and
  roughest floor); ``--range F`` asks for J, B within ±F of the chair's instead, a box
  nobody argued for (±50 % includes a 49 kg chair-plus-rider and half the rolling loss).
  The margin is printed either way: the largest ±F box around the chair's J, B over which
  the configured J_n, B_n stay stable, and which bound limits it;
* the stopping-force check (5.5)–(5.6): a door ratio above 1 (B_M > B) makes the
  controlled chair harder to stop than an uncontrolled one at the same speed; the report
  warns with the figure (the daemon refuses a velocity reference with such a design);
* the forward attenuation's impedance (4.1), 1/(J s + B) → 1/((J + J_d) s + (B + B_d)):
  corner frequencies B/J and (B + B_d)/(J + J_d), the speed attenuation B/(B + B_d) and
  the hands-off roll-back speed on a 1:20 slope;
* the lateral rejection, force type (4.9)–(4.10) (corners 1/τ and B/J, steady heading
  offset) or position type (4.13) (natural frequency, damping ratio, stiffness).

With ``--plot``, Bode plots of the achieved velocity-per-torque responses beside the
uncontrolled chair (as fig. 2.7 of the reference): forward disturbance → θ̇, lateral
disturbance → Δθ̇, human torque → wheel speed with the sensorless assist. The curves are
the continuous-time designs (the loop's sample rate is far above every corner).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from hfmcd.control.impedance import closed_loop_poly, impedance_tf
from hfmcd.control.metrics import (AssistMetrics, RobustStability, assist_metrics, closed_loop_tf,
                                   door_ratio, robust_stability)
from hfmcd.core import CoreConfig
from hfmcd.params.schema import ParamSet
from hfmcd.types import GRAVITY_M_S2

SLOPE_RAD = math.atan(1 / 20)              # a 1:20 ramp, the wheelchair ramps' usual limit
J_FACTORS = (0.5, 0.75, 1.0, 1.25, 1.5)    # nominal J_n / real J in the table
B_FACTORS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)  # nominal B_n / real B in the table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("design", help="design numbers of a parameter set: assist metrics, stability, impedances",
                       description="Print the design metrics of the sensorless assist (5.6), (5.8)-(5.11), "
                                   "its stability under modelling errors (5.15), and the corner "
                                   "frequencies of the forward and lateral impedances.")
    p.add_argument("--config", metavar="FILE", help="YAML parameter file (default: /etc/hfmcd/hfmcd.yaml "
                   "if it exists, else the defaults)")
    p.add_argument("--range", type=float, default=None, metavar="F",
                   help="check the real chairs within ±F of the chair's J, B instead of the box the "
                        "daemon validates (sensorless.J_real_*, B_real_*; the default)")
    p.add_argument("--plot", metavar="FILE.png", help="write Bode plots of the achieved impedances")
    p.set_defaults(func=main)


@dataclass(frozen=True)
class StabilityTable:
    """``stable[i][j]``: nominal J_n = J_FACTORS[i]·J, B_n = B_FACTORS[j]·B is stable for
    every real chair in J ∈ J_range, B ∈ B_range (``box``: which box, in words)."""

    fraction: float | None         # ±F around the chair's J, B; None: the validated box
    box: str
    J_range: tuple[float, float]
    B_range: tuple[float, float]
    J_n: tuple[float, ...]
    B_n: tuple[float, ...]
    stable: tuple[tuple[bool, ...], ...]


@dataclass(frozen=True)
class DesignReport:
    config: CoreConfig
    J_wheel: float                 # real per-wheel inertia, kg·m² (J_theta/2)
    B_wheel: float                 # real per-wheel damping, N·m·s/rad (B_theta/2)
    metrics: AssistMetrics
    table: StabilityTable
    robust_box: RobustStability    # the configured J_n, B_n over the table's box
    robust_validated: RobustStability   # over the box the daemon validates
    margin_fraction: float         # the largest ±F box around J, B that stays stable
    margin_limit: str              # what limits it (the worst corner just beyond)
    stopping_warning: str          # "" or the door-ratio warning of (5.5)-(5.6)
    forward_corner_rad_s: float    # (B + B_d)/(J + J_d)
    forward_open_corner_rad_s: float    # B/J
    forward_speed_ratio: float     # B/(B + B_d): steady speed under a constant disturbance
    rollback_m_s: float            # hands off on a 1:20 slope, attenuated
    lateral: dict[str, float]


def _chair_box(J: float, B: float, f: float) -> tuple[tuple[float, float], tuple[float, float]]:
    return (J * (1.0 - f), J * (1.0 + f)), (B * (1.0 - f), B * (1.0 + f))


def _margin(J: float, B: float, s: Any) -> tuple[float, str]:
    """Largest F (to 1e-4) with every chair in ±F of J, B stable, and the worst chair just
    beyond it; (0.999…, "") when even ±99.9 % is stable."""
    def check(f: float) -> RobustStability:
        jr, br = _chair_box(J, B, f)
        return robust_stability(jr, br, s.J_M, s.B_M, s.A, s.J_n, s.B_n, s.dob_cutoff_rad_s)

    lo, hi = 0.0, 0.999
    if not check(lo).stable:
        return 0.0, "unstable for the chair itself"
    if check(hi).stable:
        return hi, ""
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if check(mid).stable else (lo, mid)
    w = check(hi)
    return lo, f"real J = {w.J_worst:.4g} kg·m², B = {w.B_worst:.4g} N·m·s/rad just beyond"


def _stopping_warning(B: float, s: Any) -> str:
    ratio = door_ratio(B, s.B_M, s.A)
    if ratio <= 1.0:
        return ""
    return (f"WARNING: B_M = {s.B_M:g} > B = {B:g} N·m·s/rad: stopping the chair against a velocity "
            f"reference takes {ratio:.3g}× the torque an uncontrolled chair at the same speed needs "
            "((5.5)-(5.6), door ratio > 1), and the assist slows the chair (K'·B < 1); "
            "the daemon refuses sensorless.v_ref_rad_s != 0 with it")


def design_report(params: ParamSet, range_fraction: float | None = None) -> DesignReport:
    """The numbers of the module docstring; ParameterError names a refused parameter.

    range_fraction None (the default) checks the box the daemon validates; F in [0, 1)
    the chairs within ±F of the chair's J, B."""
    from hfmcd.errors import ParameterError
    from hfmcd.params.mapping import core_config

    if range_fraction is not None and not (0.0 <= range_fraction < 1.0):
        raise ParameterError("--range", range_fraction, "must be in [0, 1): the real J, B stay positive")
    cfg = core_config(params)
    chair, s = cfg.chair, cfg.sensorless
    assert s is not None and cfg.attenuation is not None
    J, B = chair.J_theta / 2.0, chair.B_theta / 2.0
    m = assist_metrics(J, B, s.J_M, s.B_M, s.A, s.J_n, s.B_n)
    if range_fraction is None:
        J_range, B_range = (s.J_real_min, s.J_real_max), (s.B_real_min, s.B_real_max)
        box = ("the box the daemon validates (sensorless.J_real_*, B_real_*: the riders and "
               "floors the chair is set up for)")
    else:
        J_range, B_range = _chair_box(J, B, range_fraction)
        box = f"±{range_fraction:.0%} of the chair's J, B (--range; not the box the daemon validates)"
    J_n = tuple(sorted({round(k * J, 9) for k in J_FACTORS} | {s.J_n}))
    B_n = tuple(sorted({round(k * B, 9) for k in B_FACTORS} | {s.B_n}))
    stable = tuple(tuple(robust_stability(J_range, B_range, s.J_M, s.B_M, s.A, jn, bn,
                                          s.dob_cutoff_rad_s).stable for bn in B_n) for jn in J_n)
    table = StabilityTable(range_fraction, box, J_range, B_range, J_n, B_n, stable)
    robust_box = robust_stability(J_range, B_range, s.J_M, s.B_M, s.A, s.J_n, s.B_n, s.dob_cutoff_rad_s)
    robust_val = robust_stability((s.J_real_min, s.J_real_max), (s.B_real_min, s.B_real_max),
                                  s.J_M, s.B_M, s.A, s.J_n, s.B_n, s.dob_cutoff_rad_s)
    att = cfg.attenuation
    Jf, Bf = chair.J_theta, chair.B_theta
    J_tot, B_tot = Jf + att.J_d, Bf + att.B_d
    # gravity on the mean wheel angle: m g r sin φ with m r² ≈ J_theta (types.ChairModel)
    d_slope = Jf * GRAVITY_M_S2 * math.sin(SLOPE_RAD) / chair.wheel_radius_m
    margin, limit = _margin(J, B, s)
    return DesignReport(
        config=cfg, J_wheel=J, B_wheel=B, metrics=m, table=table, robust_box=robust_box,
        robust_validated=robust_val, margin_fraction=margin, margin_limit=limit,
        stopping_warning=_stopping_warning(s.B_real_min, s),
        forward_corner_rad_s=B_tot / J_tot,
        forward_open_corner_rad_s=Bf / Jf if Bf > 0 else 0.0,
        forward_speed_ratio=Bf / B_tot if B_tot > 0 else math.nan,
        rollback_m_s=chair.wheel_radius_m * d_slope / B_tot if B_tot > 0 else math.inf,
        lateral=_lateral(cfg))


def _lateral(cfg: CoreConfig) -> dict[str, float]:
    chair = cfg.chair
    J, B = chair.J_yaw, chair.B_yaw
    heading_per_rad = chair.wheel_radius_m / chair.track_m     # ψ per rad of Δθ
    if cfg.lateral_type == "force":
        lf = cfg.lateral_force
        assert lf is not None
        # steady Δθ offset of a constant d is τ·d/(B + B_d) with fig. 4.17's C_1 (lateral.py);
        # per N·m of d_lat, in heading
        b_lat = B + lf.B_d
        return {"type": 1.0, "tau_s": lf.tau_s, "corner_q_rad_s": 1.0 / lf.tau_s,
                "corner_plant_rad_s": b_lat / (J + lf.J_d), "B_d": lf.B_d,
                "heading_per_nm": lf.tau_s / b_lat * heading_per_rad if b_lat > 0 else math.inf}
    if cfg.lateral_type == "position":
        lp = cfg.lateral_position
        assert lp is not None
        Jt, Bt = J + lp.J_d, B + lp.B_d + lp.K_D
        return {"type": 2.0, "omega_n_rad_s": math.sqrt(lp.K_P / Jt), "zeta": Bt / (2.0 * math.sqrt(lp.K_P * Jt)),
                "heading_per_nm": heading_per_rad / lp.K_P}
    return {"type": 0.0}


# ---------------------------------------------------------------------------- responses
Tf = tuple[np.ndarray, np.ndarray]


def responses(cfg: CoreConfig) -> dict[str, tuple[Tf, Tf, str]]:
    """Velocity per torque, (num, den) in powers of s: name -> (uncontrolled, achieved, label)."""
    chair, att, s = cfg.chair, cfg.attenuation, cfg.sensorless
    assert att is not None and s is not None
    out: dict[str, tuple[Tf, Tf, str]] = {}
    Jf, Bf = chair.J_theta, chair.B_theta
    c = impedance_tf(att.J_d, att.B_d, 0.0, att.derivative_cutoff_rad_s, cfg.dt, att.method)
    # P/(1 + P C) with the nominal model equal to the chair: den_C / ((J s + B) den_C + num_C)
    out["forward"] = ((np.array([1.0]), np.array([Jf, Bf])),
                      (np.array(c.den), closed_loop_poly(Jf, Bf, c)),
                      "forward: disturbance → θ̇ (attenuation, fig. 4.5)")
    Jy, By = chair.J_yaw, chair.B_yaw
    open_yaw = (np.array([1.0]), np.array([Jy, By]))
    if cfg.lateral_type == "force":
        lf = cfg.lateral_force
        assert lf is not None
        # P/(1 + P C_1)·τs/(τs + 1), C_1 = J_d s + B_d (its derivative filter left out)
        out["lateral"] = (open_yaw, (np.array([lf.tau_s, 0.0]),
                                     np.polymul([Jy + lf.J_d, By + lf.B_d], [lf.tau_s, 1.0])),
                          "lateral: d_lat → Δθ̇ (force type with C_1, (4.9)-(4.10))")
    elif cfg.lateral_type == "position":
        lp = cfg.lateral_position
        assert lp is not None
        cp = impedance_tf(lp.J_d, lp.B_d + lp.K_D, lp.K_P, lp.derivative_cutoff_rad_s, cfg.dt, lp.method)
        out["lateral"] = (open_yaw, (np.array(cp.den), closed_loop_poly(Jy, By, cp)),
                          "lateral: d_lat → Δθ̇ (position type, (4.13))")
    J, B = chair.J_theta / 2.0, chair.B_theta / 2.0
    out["sensorless"] = ((np.array([1.0]), np.array([J, B])),
                         closed_loop_tf(J, B, s.J_M, s.B_M, s.A, s.J_n, s.B_n, s.dob_cutoff_rad_s),
                         "one wheel: human torque → ω (sensorless assist, (5.15))")
    return out


def bode_plot(cfg: CoreConfig, path: str) -> None:
    """Write the Bode plots (magnitude and phase per response) to `path`."""
    from scipy import signal

    from hfmcd.replay.plot import PlotError, pyplot

    plt = pyplot()
    resp = responses(cfg)
    w = np.logspace(-3, 3, 600)
    fig, ax = plt.subplots(2, len(resp), figsize=(5.2 * len(resp), 7), sharex=True, squeeze=False)
    for k, (name, (open_tf, closed_tf, label)) in enumerate(resp.items()):
        for tf, style, lab in ((open_tf, dict(color="0.5", ls="--"), "uncontrolled chair"),
                               (closed_tf, dict(color="tab:blue"), "achieved")):
            _, h = signal.freqs(tf[0], tf[1], worN=w)
            ax[0][k].semilogx(w, 20 * np.log10(np.abs(h)), label=lab, **style)
            ax[1][k].semilogx(w, np.degrees(np.unwrap(np.angle(h))), **style)
        ax[0][k].set_title(label, fontsize=9)
        ax[0][k].set_ylabel("|velocity / torque| (dB, rad/s per N·m)")
        ax[1][k].set_ylabel("phase (°)")
        ax[1][k].set_xlabel("frequency (rad/s)")
        ax[0][k].legend(fontsize=8)
        for a in (ax[0][k], ax[1][k]):
            a.grid(True, which="both", lw=0.3, alpha=0.6)
    fig.suptitle("achieved impedances (velocity per torque) beside the uncontrolled chair", fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise PlotError(f"{path}: cannot write: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------------- text
def _hz(w: float) -> str:
    return f"{w:.3g} rad/s ({w / (2 * math.pi):.3g} Hz)"


def report_text(rep: DesignReport) -> str:
    cfg, m, s = rep.config, rep.metrics, rep.config.sensorless
    assert s is not None and cfg.attenuation is not None
    r = cfg.chair.wheel_radius_m
    t = rep.table
    lines = [
        f"chair, per wheel: J = {rep.J_wheel:.4g} kg·m², B = {rep.B_wheel:.4g} N·m·s/rad "
        f"(J_theta/2, B_theta/2; r = {r:g} m)",
        "",
        f"sensorless assist (ch. 5), per wheel: J_M = {s.J_M:g}, B_M = {s.B_M:g}, A = {s.A:g}; "
        f"observer J_n = {s.J_n:g}, B_n = {s.B_n:g}, ω_c = {s.dob_cutoff_rad_s:g} rad/s",
        f"  K'   = {m.K_prime:.4g} rad/s per N·m ({m.K_prime * r:.4g} m/s per N·m)   DC gain (5.8)",
        f"  K'·B = {m.assist_ratio_dc:.4g}   DC speed over the unassisted chair's",
        f"  τ_b' = {m.tau_b_prime_s:.4g} s   J/(B + A), the velocity loop",
        f"  τ_l  = {m.tau_l_s:.4g} s   J_M/B_M, the target impedance",
        f"  τ_h  = {m.tau_h_s:.4g} s   J_M/(B_M + A), the zero",
        f"  jerk peak = {m.jerk_peak:.4g} (rad/s²)/N·m = 1/J (5.11); ratio to a plain amplifier "
        f"τ_h/τ_l = {m.jerk_peak_ratio:.4g}",
        f"  stopping-force ratio A·B_M/(B_M + A) = {m.stopping_force_ratio:.4g} N·m per rad/s (5.6); "
        f"door ratio = {m.door_ratio:.4g} (1/{1 / m.door_ratio:.3g}; above 1 the chair is harder to stop "
        f"than an uncontrolled one)",
        f"  (5.15) with the real J, B: J_n < {m.J_n_max:.4g}, B_n < {m.B_n_max:.4g}: "
        f"{'stable' if m.stable else 'UNSTABLE'} (ideal observer)",
        "",
        f"robust stability, observer filter ω_c = {s.dob_cutoff_rad_s:g} rad/s, every real chair with "
        f"J in [{t.J_range[0]:.4g}, {t.J_range[1]:.4g}], B in [{t.B_range[0]:.4g}, {t.B_range[1]:.4g}]: "
        f"{t.box}",
        "  J_n \\ B_n " + "".join(f"{b:>9.4g}" for b in t.B_n),
    ]
    for jn, row in zip(t.J_n, t.stable):
        cells = "".join(f"{('stable' if ok else '-'):>9}" for ok in row)
        mark = " <- configured J_n" if jn == s.J_n else ""
        lines.append(f"  {jn:>9.4g} {cells}{mark}")
    boxes = [("box the daemon validates", rep.robust_validated,
              f"J in [{s.J_real_min:g}, {s.J_real_max:g}], B in [{s.B_real_min:g}, {s.B_real_max:g}]")]
    if t.fraction is not None:
        boxes.insert(0, (f"±{t.fraction:.0%} box", rep.robust_box, None))
    for label, rs, box in boxes:
        where = f" ({box})" if box else ""
        verdict = "stable" if rs.stable else "UNSTABLE"
        lines.append(f"  configured J_n = {s.J_n:g}, B_n = {s.B_n:g} over the {label}{where}: {verdict}; "
                     f"worst real J = {rs.J_worst:.4g}, B = {rs.B_worst:.4g}")
    lines.append(f"  margin: the configured J_n, B_n stay stable for every chair within "
                 f"±{rep.margin_fraction:.1%} of J = {rep.J_wheel:.4g}, B = {rep.B_wheel:.4g}"
                 + (f" ({rep.margin_limit})" if rep.margin_limit else ""))
    if rep.stopping_warning:
        lines.append("  " + rep.stopping_warning)
    att = cfg.attenuation
    lines += [
        "",
        f"forward attenuation (4.1): J_d = {att.J_d:g}, B_d = {att.B_d:g} on J = {cfg.chair.J_theta:g}, "
        f"B = {cfg.chair.B_theta:g}",
        f"  corner (B + B_d)/(J + J_d) = {_hz(rep.forward_corner_rad_s)}; uncontrolled B/J = "
        f"{_hz(rep.forward_open_corner_rad_s)}",
        f"  steady speed under a constant disturbance: ×{rep.forward_speed_ratio:.3g} (B/(B + B_d)); "
        f"hands off on a 1:20 slope it rolls back at {rep.rollback_m_s:.3g} m/s",
    ]
    lat = rep.lateral
    if lat["type"] == 1.0:
        lines += [f"lateral rejection, force type (4.9)-(4.10): τ = {lat['tau_s']:g} s, "
                  f"C_1 on the lateral axis B_d = {lat['B_d']:g} N·m·s/rad",
                  f"  corners 1/τ = {_hz(lat['corner_q_rad_s'])}, yaw (B + B_d)/(J + J_d) = "
                  f"{_hz(lat['corner_plant_rad_s'])}; "
                  f"steady heading offset {lat['heading_per_nm']:.3g} rad per N·m of d_lat"]
    elif lat["type"] == 2.0:
        lines += ["lateral rejection, position type (4.13):",
                  f"  ω_n = {_hz(lat['omega_n_rad_s'])}, ζ = {lat['zeta']:.3g}; steady heading error "
                  f"{lat['heading_per_nm']:.3g} rad per N·m of d_lat"]
    else:
        lines.append("lateral rejection: off")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from hfmcd.cli.run import load_params

    params = load_params(args.config)
    rep = design_report(params, args.range)
    print(report_text(rep))
    if args.plot:
        bode_plot(rep.config, args.plot)
        print(f"{args.plot}: Bode plots written", file=sys.stderr)
    return 0


__all__: list[Any] = ["DesignReport", "StabilityTable", "bode_plot", "design_report", "register",
                      "report_text", "responses"]
