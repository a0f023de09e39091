"""The rim witness (hfmcd.estimation.rim_witness): what it expects, how fast it judges."""

from __future__ import annotations

import math

import pytest

from hfmcd.errors import ParameterError
from hfmcd.estimation.rim_witness import RimWitness, RimWitnessConfig
from hfmcd.types import GRAVITY_M_S2

DT = 0.002
W = RimWitness(RimWitnessConfig(dt=DT))


def run(n: int, rim: tuple[float, float], r_hat: tuple[float, float] = (0.0, 0.0),
        omega: float = 0.0, sin_slope: float = 0.0, quiet: bool = False, state=None):
    s = W.initial_state() if state is None else state
    out = []
    for _ in range(n):
        s, o = W.step(s, rim[0], rim[1], r_hat[0], r_hat[1], omega, omega, sin_slope, 0.0, True, quiet)
        out.append(o)
    return s, out


def first_trip(outs) -> int | None:
    return next((k for k, o in enumerate(outs) if o.level >= 1.0), None)


def test_agreeing_rims_never_accumulate_and_are_followed() -> None:
    s, outs = run(2000, (10.0, 9.0), (10.5, 8.0))
    assert max(o.level for o in outs) == 0.0
    assert (outs[-1].assist_l_nm, outs[-1].assist_r_nm) == (10.0, 9.0)


@pytest.mark.parametrize("lie, within_s", [(40.0, 0.03), (-60.0, 0.03), (25.0, 0.05)])
def test_a_gross_lie_at_rest_trips_within_tens_of_ms(lie: float, within_s: float) -> None:
    # the rider's hands off, the chair at rest (the witness sees 0): the lie starts at once
    s, _ = run(500, (0.0, 0.0))
    s, outs = run(100, (lie, 0.0), state=s)
    k = first_trip(outs)
    assert k is not None and (k + 1) * DT <= within_s, k
    # and from its first period the assist follows the smaller of the two: nothing
    assert all(abs(o.assist_l_nm) < 1e-9 for o in outs)


def test_the_time_to_trip_shortens_as_the_disagreement_grows() -> None:
    times = []
    for lie in (9.0, 12.0, 20.0, 40.0):
        s, _ = run(200, (0.0, 0.0))
        # a lie that grows like a hand's push (no rate violation), so only the sum judges it
        ramp = [lie * min(1.0, k / 100) for k in range(1500)]
        for k, v in enumerate(ramp):
            s, o = W.step(s, v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, False)
            if o.level >= 1.0:
                times.append(k)
                break
        else:
            times.append(math.inf)
    assert times == sorted(times, reverse=True) and len(set(times)) == 4, times
    # 9 N·m, a 50 % excess over the 6 N·m tolerance: (3 N·m × 1.5) a second against the 0.8 N·m·s
    # budget is 0.18 s once the 0.2 s ramp is up; not at once
    assert times[0] > 0.25 / DT


def test_small_disagreements_are_tolerated_for_ever() -> None:
    s, outs = run(5000, (5.5, -5.5))
    assert max(o.level for o in outs) == 0.0


def test_a_heavy_chair_on_a_slope_is_learned_not_judged() -> None:
    # a chair 60 kg heavier than nominal, rolling steadily up a 0.08 rad slope, hands on the
    # rims with 10 N·m: the nominal expectation is short by ½ ΔM g r sin β on each wheel
    dm = 60.0
    sin_b = math.sin(0.08)
    short = 0.5 * dm * GRAVITY_M_S2 * 0.30 * sin_b          # 7.1 N·m
    s, outs = run(3000, (10.0, 10.0), (10.0 - short, 10.0 - short), omega=2.0, sin_slope=sin_b)
    assert max(o.level for o in outs) < 1.0
    assert outs[-1].mass_offset_kg == pytest.approx(dm, rel=0.05)
    assert abs(outs[-1].error_l_nm) < 0.5


def test_no_mass_explains_an_offset_on_level_ground() -> None:
    s, outs = run(3000, (20.0, 20.0), (0.0, 0.0), omega=2.0)
    assert first_trip(outs) is not None
    assert outs[-1].mass_offset_kg == 0.0                   # x = 0: nothing to learn from


def test_while_quiet_nothing_accumulates_but_a_step_no_hand_makes_is_judged() -> None:
    s, outs = run(1000, (15.0, 15.0), (0.0, 0.0), quiet=True)   # casters up: the witness is off
    assert max(o.level for o in outs) == 0.0
    assert outs[-1].assist_l_nm == 15.0                          # the rim is followed
    s, _ = run(200, (0.0, 0.0), quiet=True)
    s, outs = run(100, (40.0, 40.0), quiet=True, state=s)        # 40 N·m in one period
    assert first_trip(outs) is not None
    assert outs[0].suspect and outs[0].assist_l_nm == 0.0


def test_a_stale_rim_resets_the_sums() -> None:
    s, _ = run(10, (40.0, 0.0))
    s, o = W.step(s, 40.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False)
    assert o.level == 0.0


def test_the_observers_never_take_a_doubted_rim_as_known_input() -> None:
    s, _ = run(500, (0.0, 0.0))
    assert W.model_input(s, 0.5, 0.0) == (0.5, 0.0)       # a hand's step: believed
    assert W.model_input(s, 40.0, 0.0) == (0.0, 0.0)      # no hand's: last agreed value


@pytest.mark.parametrize("field, value", [("tol_nm", 0.0), ("budget_nm_s", 0.0), ("dt", 1.0),
                                          ("mass_time_s", 0.0), ("lateral_nm", -1.0)])
def test_bad_parameters_are_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(ParameterError) as exc:
        RimWitnessConfig(**{field: value})
    assert exc.value.name == field
