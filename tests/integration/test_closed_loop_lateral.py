"""Lateral disturbance rejection on a cross slope in closed loop (figs. 4.19–4.22,
(4.9)–(4.13)).

A 1:20 camber, right side lower: the body's CoG, 9 cm ahead of the axle, and the load it
shifts onto the low wheel turn the chair downhill with d_lat = −4.3 … −4.5 N·m on the
wheel-angle difference (the simulator's truth along the run; it falls a little with speed).
Equal strokes onto the camber, then coasting across it; heading change over 10 m
(CONVENTIONAL assist, default parameters otherwise).
"""

from __future__ import annotations

import math

import pytest

from hfmcd.sim import experiments as ex

D_LAT_NM = 4.5          # largest |d_lat| on the camber, N·m (the simulator's truth)
R, TRACK = 0.30, 0.56   # heading = r Δθ / track


@pytest.fixture(scope="module")
def runs() -> dict[str, ex.Lateral]:
    return {t: ex.lateral(t) for t in ("none", "force", "position")}


def test_without_lateral_control_the_chair_turns_downhill(runs) -> None:
    """Casters carry no cornering force (§4.3.1): nothing holds the heading, the chair
    turns right (downhill) until it runs down the fall line (more than 45° in 10 m); there
    the core's descent brake holds it below the downhill stop, which does not fire."""
    r = runs["none"]
    assert r.heading_change_rad < -math.radians(45.0)
    assert not r.safe_stop


def test_position_type_holds_the_heading(runs) -> None:
    """(4.13): a constant d_lat leaves Δθ = d_lat/K_P, i.e. a heading error of
    r/track · 4.5/100 = 1.4° (K_P = 100 N·m/rad). Claim: within 2° over 10 m (the
    transient of the 0.5 m camber transition rides on the ζ = 0.7 loop; the bound allows
    1.5 × the static offset) and no safety stop."""
    r = runs["position"]
    assert r.distance_m > 9.5
    assert abs(r.heading_change_rad) < math.radians(2.0)
    assert not r.safe_stop


def test_force_type_leaves_its_offset_and_no_turn(runs) -> None:
    """Force type ((4.9), (4.10)) with fig. 4.17's C_1 on the lateral axis: far from the
    uncontrolled turn, no safety stop (the closed form is the next test's)."""
    r = runs["force"]
    assert r.distance_m > 9.5
    assert abs(r.heading_change_rad) < 0.05 * abs(runs["none"].heading_change_rad)
    assert not r.safe_stop


def _bench():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "bench" / "accuracy.py"
    spec = importlib.util.spec_from_file_location("bench_accuracy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("cross_rad", [0.05, 0.12])
def test_force_type_offset_is_the_closed_form(cross_rad: float) -> None:
    """(4.9) with C_1: e_lat/d_lat = P/(1 + P C_1)·τs/(τs + 1), so a constant d_lat leaves
    Δθ = (τ + dt) d_lat/(B_yaw + B_d,lat) (one sample more than (4.9), lateral.py), with
    B_d,lat = B_d/2 = 10 N·m·s/rad the forward attenuation's per-wheel C_1: 1.3° of
    heading on 1:20 (d_lat ≈ −4.6 N·m), against 14° with the observer alone (C_1 left off
    the lateral axis). Measured: the camber's share of the heading change (the same
    strokes on level ground subtracted, bench/accuracy.py's ``camber``). Claim: between
    half and 1.1 × the closed form — the casters' drag, which the yaw model B_yaw = 1 leaves
    out, adds yaw damping and lowers the offset (0.65–0.75 × measured at 0.03–0.12 rad);
    1.1 allows for d_lat's variation along the run."""
    cfg = ex.config()
    f = _bench().camber("force", cross_rad)
    b_lat = cfg.chair.B_yaw + cfg.attenuation.B_d / 2.0
    closed = ((cfg.lateral_force.tau_s + cfg.dt) * f.d_lat_nm / b_lat
              * cfg.chair.wheel_radius_m / cfg.chair.track_m)
    assert f.d_lat_nm < -2.0                       # the camber turns the chair right
    assert 0.5 * abs(closed) < abs(f.heading_rad) < 1.1 * abs(closed)
    assert f.heading_rad < 0 and not f.safe_stop

def _steering(lateral_type: str) -> tuple[float, float]:
    """Level ground, CONVENTIONAL: two strokes with the left hand at half the right's (a
    steering input, assisted like any push); (heading 2 s after the last stroke, the
    heading of the nominal yaw model J_yaw Δθ̈ + B_yaw Δθ̇ = Δτ driven by the rims' and
    the feedforward assist's difference as the core saw them)."""
    from scipy import signal

    from hfmcd.sim.closedloop import run_closed_loop
    from hfmcd.sim.rider import PushStrokes
    from hfmcd.sim.scenarios import Scenario, level_course
    from hfmcd.types import AssistMode

    rider = PushStrokes(peak_nm=5.0, push_s=0.6, recovery_s=0.6, lean_rad=-0.08, stop_s=2.0,
                        left_gain=0.5)
    sc = Scenario("steer", ex.HOLD_S + 4.0, level_course(), ex.after_startup(rider), seed=6)
    cfg = ex.config({"lateral.type": ex.LATERAL_TYPES[lateral_type]})
    known, heading = [], 0.0
    for s in run_closed_loop(sc, cfg, AssistMode.CONVENTIONAL):
        c, ti = s.output.contributions, s.tick_input
        known.append(ti.rim_torque_r_nm - ti.rim_torque_l_nm + c.feedforward_r_nm - c.feedforward_l_nm)
        heading = s.truth.heading_rad
    ch = cfg.chair
    yaw = signal.cont2discrete(([1.0], [ch.J_yaw, ch.B_yaw, 0.0]), cfg.dt, method="zoh")
    _, dth = signal.dlsim(yaw, known)
    return heading, ch.wheel_radius_m / ch.track_m * float(dth[-1, 0])


@pytest.mark.parametrize("lateral_type", ["position", "force"])
def test_the_assisted_steering_input_is_not_resisted(lateral_type: str) -> None:
    """(4.11)-(4.13), fig. 4.17: the nominal yaw model follows the rider's rim difference
    *and* the assist's, so a steering push turns the chair as that model says. Driven by
    the rim difference alone, the position type resisted the assisted share and turned the
    chair 1/(1 + α) = 0.4 of it. Claim: within 15 % of the nominal model's turn (the
    chair's casters add yaw drag the model does not know: the rest is the controllers'
    tracking error of that drag, d/K_P for the position type, transient for the force
    type's C_1)."""
    heading, nominal = _steering(lateral_type)
    assert nominal > math.radians(20.0)          # the case is real: a clear left turn
    assert abs(heading / nominal - 1.0) < 0.15
