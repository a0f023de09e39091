"""The motor nodes' DAMPING loop (hfmcd.sim.damping) and the torque limiter's braking exemption."""

from __future__ import annotations

import pytest

from hfmcd.control import TorqueLimiter
from hfmcd.errors import ParameterError
from hfmcd.sim.damping import SpeedHold


def test_the_speed_loop_holds_a_wheel_against_a_steady_pull() -> None:
    # one wheel of a 150 kg chair on 0.12 rad: J_w = 7 kg·m², a 26 N·m pull downhill
    hold, J, pull, dt = SpeedHold(), 7.0, -26.0, 0.001
    w = integral = 0.0
    for _ in range(20000):
        integral, tau = hold.step(integral, w, dt)
        w += (tau + pull) / J * dt
    assert abs(w) < 1e-3                   # at rest: held, not creeping
    assert tau == pytest.approx(26.0, rel=1e-3)


def test_it_saturates_at_its_torque_limit_and_does_not_wind_up() -> None:
    hold = SpeedHold(max_torque_nm=30.0)
    integral = 0.0
    for _ in range(10000):
        integral, tau = hold.step(integral, 5.0, 0.002)
    assert tau == -30.0
    assert abs(hold.ki_nm_rad * integral) <= 30.0 + 1e-9


@pytest.mark.parametrize("field", ["kp_nm_s_rad", "ki_nm_rad", "max_torque_nm"])
def test_bad_gains_are_refused_by_name(field: str) -> None:
    with pytest.raises(ParameterError) as exc:
        SpeedHold(**{field: -1.0})
    assert exc.value.name == field


def test_a_derate_withdraws_propulsion_but_never_braking() -> None:
    lim = TorqueLimiter(30.0, 1e6, 0.002)
    s = lim.initial_state()
    s, (l, r), _ = lim.step(s, 10.0, -10.0, 0.0, velocity=1.0)
    assert (l, r) == (0.0, -10.0)          # forward on a forward-rolling chair: cut; braking: kept
    s, (l, r), _ = lim.step(lim.initial_state(), 10.0, -10.0, 0.0, velocity=-1.0)
    assert (l, r) == (10.0, 0.0)
    s, (l, r), _ = lim.step(lim.initial_state(), 10.0, -10.0, 0.5)
    assert (l, r) == (5.0, -5.0)            # no speed given: the scale acts on both
