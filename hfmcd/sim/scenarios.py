"""Scenarios as data: the ground along the path, what the rider does, and the seed (L1, pure).

The ground is a course of straight segments laid along the path the chair travels (indexed by
the distance s = r θ its wheels have rolled, forward positive, so rolling back down a hill
comes back over the same ground), joined by short smooth transitions. The first segment
extends backward from s = 0 and the last one forward past its end. What the rider does is a
pattern in time (`hfmcd.sim.rider`) with the speed the rider means to hold (``cruise_m_s``):
the rider watches the chair's speed (pushes less when it is fast, grips when it runs away)
but not where it is, so in chained scenarios (the tour) the parts are timed for the assisted
chair; without assist the tour's rider falls behind its timeline (stalls on the hill).

`SCENARIOS` holds the named scenarios, each short enough for fast tests: the scenario files
shipped in the package (``hfmcd/sim/scenario_files/*.yaml``), read by the loader that reads
a user's (``hfmcd.sim.scenario_file``, docs/simulator.md). Reading them is this module's
only I/O, once at import.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import GroundSlope
from hfmcd.sim.rider import RiderPattern
from hfmcd.types import require_positive, require_range

_MAX_SLOPE_RAD = 0.35       # 20°: far steeper than any ramp a wheelchair should use


@dataclass(frozen=True, slots=True)
class Segment:
    """A straight piece of ground.

    along_slope_rad: uphill positive in the direction of travel; cross_slope_rad: right side
    lower positive; heading_rad: the road's direction in the world frame (left positive).
    """

    length_m: float
    along_slope_rad: float = 0.0
    cross_slope_rad: float = 0.0
    heading_rad: float = 0.0

    def __post_init__(self) -> None:
        require_positive("length_m", self.length_m)
        require_range("along_slope_rad", self.along_slope_rad, -_MAX_SLOPE_RAD, _MAX_SLOPE_RAD,
                      "rad")
        require_range("cross_slope_rad", self.cross_slope_rad, -_MAX_SLOPE_RAD, _MAX_SLOPE_RAD,
                      "rad")
        require_range("heading_rad", self.heading_rad, -2 * math.pi, 2 * math.pi, "rad")


@dataclass(frozen=True, slots=True)
class Course:
    """Segments one after another along the path.

    Where two segments meet, slope, cross slope and road heading blend linearly over
    `transition_m` centred on the joint: a rounded crest or sag and a warped camber change, as
    a paved surface has, rather than a fold the chair could not roll over smoothly. The frame
    rests on the chord from the rear wheels to the casters, whose pitch is taken as the
    slope half-way between them (exact for a uniform slope, second-order in a transition).
    """

    segments: tuple[Segment, ...]
    transition_m: float = 0.5
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _uniform: tuple[GroundSlope, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.segments or not all(isinstance(g, Segment) for g in self.segments):
            raise ParameterError("segments", self.segments, "must be a non-empty tuple of Segment")
        require_positive("transition_m", self.transition_m)
        for g in self.segments[1:-1]:
            if g.length_m < self.transition_m:
                raise ParameterError("length_m", g.length_m,
                                     f"must be >= transition_m = {self.transition_m} m "
                                     "for a segment between two others")
        starts = [0.0]
        for g in self.segments[:-1]:
            starts.append(starts[-1] + g.length_m)
        object.__setattr__(self, "_starts", tuple(starts))
        object.__setattr__(self, "_uniform", tuple(
            GroundSlope(g.along_slope_rad, g.cross_slope_rad, g.heading_rad, g.along_slope_rad)
            for g in self.segments))

    @property
    def length_m(self) -> float:
        """Sum of the segment lengths (the last one continues beyond)."""
        return sum(g.length_m for g in self.segments)

    def _blend(self, s: float) -> tuple[int, float]:
        """(segment index at s, weight of the next segment in a transition, else 0)."""
        starts = self._starts
        i = bisect_right(starts, s) - 1
        if i < 0:
            i = 0
        half = 0.5 * self.transition_m
        if i > 0 and s - starts[i] < half:           # in the transition into segment i
            return i - 1, (s - starts[i] + half) / self.transition_m
        if i + 1 < len(starts) and starts[i + 1] - s < half:
            return i, (s - starts[i + 1] + half) / self.transition_m
        return i, 0.0

    def _value(self, i: int, w: float) -> tuple[float, float, float]:
        a = self.segments[i]
        if w == 0.0:
            return a.along_slope_rad, a.cross_slope_rad, a.heading_rad
        b = self.segments[i + 1]
        return (a.along_slope_rad + w * (b.along_slope_rad - a.along_slope_rad),
                a.cross_slope_rad + w * (b.cross_slope_rad - a.cross_slope_rad),
                a.heading_rad + w * (b.heading_rad - a.heading_rad))

    def ground_at(self, s_m: float, caster_ahead_m: float) -> GroundSlope:
        """The ground under a chair whose rear wheels are at path distance `s_m`."""
        i, w = self._blend(s_m)
        j, wc = self._blend(s_m + 0.5 * caster_ahead_m)
        if w == 0.0 and wc == 0.0 and i == j:
            return self._uniform[i]
        along, cross, heading = self._value(i, w)
        return GroundSlope(along, cross, heading, self._value(j, wc)[0])


def level_course() -> Course:
    """Level ground without end."""
    return Course((Segment(100.0),))


@dataclass(frozen=True, slots=True)
class Scenario:
    """A run of the simulator: ground, rider, duration and seed.

    initial_charge is the battery's state of charge (0..1); initial_motor_temp_c None means
    ambient.
    """

    name: str
    duration_s: float
    course: Course
    rider: RiderPattern
    seed: int = 0
    initial_speed_m_s: float = 0.0
    initial_charge: float = 0.9
    initial_motor_temp_c: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            raise ParameterError("name", self.name, "must be a non-empty string")
        require_positive("duration_s", self.duration_s)
        if not isinstance(self.course, Course):
            raise ParameterError("course", self.course, "must be a Course")
        if not callable(self.rider):
            raise ParameterError("rider", self.rider, "must be a rider pattern (callable)")
        require_range("initial_speed_m_s", self.initial_speed_m_s, -3.0, 3.0, "m/s")
        require_range("initial_charge", self.initial_charge, 0.0, 1.0)


#: Every scenario begins as a rider arms the assist: seated at rest on level ground, hands
#: off the rims, for this long. The daemon arms after every node is fresh and the chair has
#: stood still with neutral rims for safety.startup_s (1 s, ≈ 1.0 s from switch-on), then
#: soft-starts over safety.scale_rise_s (0.5 s). A chair cannot arm on a slope (holding it
#: with the rims reads as a push) nor rolling, so slopes are reached from level ground.
#: (The simple rider form of a scenario file starts its strokes here.)
ARM_S = 1.5


def _shipped() -> dict[str, Scenario]:
    """The scenario files shipped in the package (hfmcd/sim/scenario_files), by name.

    Their riders hold speeds (cruise_m_s, hfmcd.sim.rider.cruise_push_scale) chosen as the
    unassisted chair's own speeds for their strokes, so that with assist the chair stays
    below the safety limits it is not meant to test: 6 km/h overspeed (1.67 m/s), 1.0 m/s
    downhill (stop), its clear speed 0.86 m/s (docs/simulator.md, "Scenario files").
    """
    from hfmcd.sim.scenario_file import shipped_names, shipped_scenario

    return {n: shipped_scenario(n).scenario for n in shipped_names()}


SCENARIOS: dict[str, Scenario] = _shipped()


def scenario(name: str) -> Scenario:
    """The named (shipped) scenario; ParameterError lists the names when it is unknown."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError("scenario", name, f"must be one of {sorted(SCENARIOS)}") from None
