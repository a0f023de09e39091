"""The shipped scenario files against a frozen copy of the Python definitions they replaced.

Every closed-loop figure and test was tuned on these scenarios: the files must give exactly
the same Scenario objects, field for field and type for type (a 18 where 18.0 was would
still compare equal but is a different value to mypyc's compiled core). The copy below is
the old hfmcd/sim/scenarios.py verbatim; do not edit it to make a test pass.
"""

from __future__ import annotations

from hfmcd.sim.rider import (HandsOff, OneHandStrokes, Overlay, PushStrokes, Sequence,
                             WheelieAction)
from hfmcd.sim.scenarios import ARM_S, Course, Scenario, Segment, level_course

# ground and rider of each named scenario; the tour reuses them
_UP = 0.05          # rad, 2.9° (1:20), a ramp a rider climbs with some effort
_CROSS = 0.05       # rad, right side lower: a steep pavement camber


# The speeds the riders mean to hold (m/s; hfmcd.sim.rider.cruise_push_scale): they push to
# reach them and not on when faster, and grip the rims when the chair runs away. Chosen as
# the unassisted chair's own speeds for these strokes, so that without assist the patterns
# act nearly as before and with assist the chair stays below the safety limits it is not
# meant to test: 6 km/h overspeed (1.67 m/s), 1.0 m/s downhill (stop), its clear speed 0.86.
_CRUISE_LEVEL = 1.2          # an everyday pushing speed, 0.47 m/s below the overspeed derate
_CRUISE_UP = 1.0             # climbing 1:20
_CRUISE_TOUR_UP = 1.1        # the tour's hill: its strokes run on over the crest to the descent
_CRUISE_CREST = 0.5          # rolling to a crest before a descent
_CRUISE_DOWN = 0.6           # descending 1:20, held 0.26 m/s below the downhill clear speed
_CRUISE_CROSS = 1.0
_CRUISE_ONE_HAND = 1.0

_LEVEL_STROKES = PushStrokes(peak_nm=18.0, start_s=1.0, stop_s=20.0, variability=0.1, seed=1,
                             cruise_m_s=_CRUISE_LEVEL)
_UPHILL_STROKES = PushStrokes(peak_nm=25.0, push_s=0.5, recovery_s=0.45, start_s=ARM_S + 0.5,
                              stop_s=ARM_S + 22.0, lean_rad=-0.08, base_lean_rad=-0.12,
                              variability=0.1, seed=2, cruise_m_s=_CRUISE_UP)
# parked on the level with the casters' chord point 0.12 m short of the crest's blend (the
# level ends at 0.6 m, its blend begins at 0.35 m, the chord point is 0.23 m ahead of the
# rear wheels): two strokes roll it over (at ≈ 4.7 s unassisted), hands off, braking grips
_DOWNHILL = Overlay((
    PushStrokes(peak_nm=15.0, start_s=ARM_S, stop_s=ARM_S + 2.0, cruise_m_s=_CRUISE_CREST),
    PushStrokes(peak_nm=12.0, push_s=0.6, recovery_s=0.6, start_s=ARM_S + 6.5, stop_s=ARM_S + 27.5,
                lean_rad=0.0, variability=0.1, seed=3, braking=True, cruise_m_s=_CRUISE_DOWN)))
_CROSS_STROKES = PushStrokes(peak_nm=12.0, start_s=ARM_S, stop_s=ARM_S + 19.5,
                             cruise_m_s=_CRUISE_CROSS)
# the push at 13 s: 26 N·m a rim, 52 N·m in all, 1.5 τ* of the default chair (τ* ≈ 34.5 N·m,
# docs/simulator.md), the plant tests' hard push: the casters lift for 0.35 s, to 0.046 rad
# the wheelie alone (the tour's last part): with the assist the push above is no longer 1.5 τ*
_WHEELIE_BALANCE = WheelieAction(start_s=2.0, lift_s=0.5, hold_s=4.0, lower_s=1.5)
_WHEELIE = Overlay((_WHEELIE_BALANCE,
                    PushStrokes(peak_nm=26.0, push_s=0.3, recovery_s=0.0, start_s=13.0,
                                stop_s=13.1, lean_rad=0.0)))
_ONE_HAND = Overlay((
    OneHandStrokes(side="right", peak_nm=10.0, rise_s=1.0, fall_s=0.5, recovery_s=0.6,
                   start_s=ARM_S + 0.5, stop_s=ARM_S + 7.0, cruise_m_s=_CRUISE_ONE_HAND),
    OneHandStrokes(side="right", peak_nm=12.0, rise_s=0.4, fall_s=0.4, recovery_s=0.7,
                   jab_nm=8.0, jab_s=0.08, start_s=ARM_S + 8.0, stop_s=ARM_S + 24.0,
                   cruise_m_s=_CRUISE_ONE_HAND)))

_TOUR_COURSE = Course((
    Segment(15.0),
    Segment(5.0, along_slope_rad=_UP),
    Segment(6.0),
    Segment(12.0, along_slope_rad=-_UP),
    Segment(6.0),
    Segment(20.0, cross_slope_rad=_CROSS),
    Segment(100.0),
))
# The tour's parts are timed for the assisted chair (tests/integration/test_closed_loop_tour.py):
# at its riders' speeds it reaches the hill at ≈ 15 s, the descent at ≈ 26 s (the hill part's
# strokes end at 24 s, then the rider holds 0.6 m/s), the camber at ≈ 54 s and leaves it before
# the one-hand part (72 s), which spins the chair in CONVENTIONAL mode on level ground. The
# hill strokes are harder than the uphill scenario's (27 against 25 N·m).
_TOUR_RIDER = Sequence((
    (0.0, PushStrokes(peak_nm=18.0, start_s=1.0, stop_s=14.0, variability=0.1, seed=11,
                      cruise_m_s=_CRUISE_LEVEL)),
    (14.0, PushStrokes(peak_nm=27.0, push_s=0.5, recovery_s=0.45, stop_s=10.0,
                       lean_rad=-0.08, base_lean_rad=-0.12, variability=0.1, seed=12,
                       cruise_m_s=_CRUISE_TOUR_UP)),
    (24.0, PushStrokes(peak_nm=12.0, stop_s=22.0, lean_rad=0.0, cruise_m_s=_CRUISE_DOWN)),
    (46.0, PushStrokes(peak_nm=12.0, stop_s=24.0, cruise_m_s=_CRUISE_CROSS)),
    (72.0, _ONE_HAND),
    (98.0, _WHEELIE_BALANCE),
))


FROZEN: dict[str, Scenario] = {
    s.name: s for s in (
        Scenario("standstill", 20.0, level_course(), HandsOff(), seed=100,
                 description="rider seated, hands off, level: observer drift and calibration"),
        Scenario("level", 30.0, level_course(), _LEVEL_STROKES, seed=101,
                 description="push strokes (fig. 5.14) for 19 s, then coasting to rest"),
        Scenario("uphill", 30.0 + ARM_S,
                 Course((Segment(3.0), Segment(60.0, along_slope_rad=_UP), Segment(50.0))),
                 _UPHILL_STROKES, seed=102,
                 description="armed at rest on the level, onto a 1:20 ramp, hard strokes leaning "
                             "forward; at 23.5 s the rider lets go and the chair rolls back "
                             "(fig. 4.9)"),
        Scenario("downhill", 30.0 + ARM_S,
                 Course((Segment(0.6), Segment(60.0, along_slope_rad=-_UP), Segment(50.0))),
                 _DOWNHILL, seed=103,
                 description="armed at rest on the level, two strokes to the crest of a 1:20 "
                             "ramp, over it hands off, braking grips from 8 s (fig. 4.10)"),
        Scenario("cross-slope", 30.0 + ARM_S,
                 Course((Segment(2.0), Segment(100.0, cross_slope_rad=_CROSS))),
                 _CROSS_STROKES, seed=104,
                 description="armed at rest on the level, then equal strokes onto a 1:20 camber, "
                             "right side lower: gravity turns the chair downhill "
                             "(figs. 4.3, 4.19–4.22)"),
        Scenario("wheelie", 20.0, level_course(), _WHEELIE, seed=105,
                 description="wheelie balanced for 4 s from 2 s, lowered; a hard push at 13 s "
                             "lifts the casters briefly without assist (fig. 4.8 zone B, fig. "
                             "3.14); assisted, it reaches the tip-over zone C"),
        Scenario("one-hand", 30.0 + ARM_S, level_course(), _ONE_HAND, seed=106,
                 description="armed at rest, then right hand only: slow strokes turn the chair "
                             "(2–8.5 s), strokes with a torque-rate jab ask to go straight "
                             "(figs. 6.4, 6.8, 6.9)"),
        Scenario("tour", 118.0, _TOUR_COURSE, _TOUR_RIDER, seed=107,
                 description="level, uphill, level, downhill, cross slope, one-hand, wheelie "
                             "(held, without the wheelie scenario's hard push)"),
    )
}
