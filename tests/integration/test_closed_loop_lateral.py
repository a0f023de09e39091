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
    turns right (downhill) until it runs down the fall line (more than 45° in 10 m) and the
    downhill-overspeed interlock stops the assist."""
    r = runs["none"]
    assert r.heading_change_rad < -math.radians(45.0)
    assert r.safe_stop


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
    """Force type ((4.9), (4.10)): e_lat/d_lat = P(1 − Q), so a constant d_lat leaves the
    constant offset Δθ = (τ + dt) d_lat/B (lateral.py: one sample more than (4.9)),
    τ = 0.1 s, B = B_yaw = 1 N·m·s/rad: 0.459 rad, 14.1° of heading, reached with the yaw
    time constant J/B = 4.3 s; the chair then keeps its heading. Claim: the heading change
    over 10 m is that offset or less (the casters' drag adds yaw damping: less), more than
    a third of it (the rejection is not stronger than designed), and far from the
    uncontrolled turn. This is the project's figure, not the dissertation's "the difference
    does not become large": with the chair's small yaw damping the force type's offset is
    large (docs/accuracy.md)."""
    r = runs["force"]
    offset = R / TRACK * (0.1 + 0.002) * D_LAT_NM / 1.0
    assert r.distance_m > 9.5
    assert -offset < r.heading_change_rad < -offset / 3.0
    assert abs(r.heading_change_rad) < 0.2 * abs(runs["none"].heading_change_rad)
    assert not r.safe_stop
