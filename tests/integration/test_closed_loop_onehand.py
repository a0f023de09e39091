"""Chapter 6's one-hand propulsion on the course of fig. 6.8, in closed loop.

Right hand only (:func:`hfmcd.sim.experiments.one_hand_scenario`): one slow stroke (torque
rate far below τ̇_0 = 20 N·m/s: K must stay 0) turns the chair left, a grip on the right rim
ends the turn near 90°, then strokes with a torque-rate jab (≈ 314 N·m/s: K latches at 1)
must drive it straight. The same course in CONVENTIONAL mode (each rim assists its own
wheel) is the reference for K = 0.

Claims, from the control law (onehand.py, fig. 6.3):
- K = 0 until the first jab: ONE_HAND's outputs are then exactly CONVENTIONAL's (the other
  wheel's assist input is τ_o + K(τ_p − τ_o) = τ_o, the balancing torques K(τ_p − τ_o)/2 are
  0), so the heading at the end of the turn agrees with CONVENTIONAL's within 1 % (the
  sigmoid gives K ≈ 1e-9, not 0);
- K latches on the first jab (within 0.1 s of its start: the jab's rate passes 24.6 N·m/s,
  K_raw = 0.99, in a few ms);
- with K = 1 each wheel carries half the push and the same assist: along the straight the
  heading changes by less than 5 % of what CONVENTIONAL does with the same strokes (which
  spins the chair: only the right wheel is assisted).
"""

from __future__ import annotations

import math

import pytest

from hfmcd.sim import experiments as ex
from hfmcd.types import AssistMode

JAB_S = ex.HOLD_S + ex.STRAIGHT_S[0]


def assert_course(onehand: ex.OneHand, conventional: ex.OneHand) -> None:
    assert math.isnan(conventional.latched_at_s)
    assert onehand.latched_at_s >= JAB_S, f"K latched at {onehand.latched_at_s} s, before the jab"
    assert onehand.latched_at_s < JAB_S + 0.1
    assert abs(onehand.turn_heading_rad / conventional.turn_heading_rad - 1.0) < 0.01
    assert onehand.turn_heading_rad > math.radians(45.0)        # it did turn left
    assert abs(onehand.straight_drift_rad) < 0.05 * abs(conventional.straight_drift_rad)
    assert onehand.straight_m > 4.0


def test_one_hand_course_with_the_default_rim_sensors() -> None:
    assert_course(ex.one_hand(AssistMode.ONE_HAND), ex.one_hand(AssistMode.CONVENTIONAL))


def test_one_hand_course_with_quiet_rim_sensors() -> None:
    """The same course with rim noise σ = 0.05 N·m (rate noise ≈ 2.3 N·m/s, the latch level
    is then 10σ away): the control law itself does what chapter 6 claims. This separates
    the law (tested here) from the noise sensitivity of its rate filter (the default-sensor test
    above; T_d = 0.02 s failed it, 0.06 s passes)."""
    assert_course(ex.one_hand(AssistMode.ONE_HAND, rim_noise_nm=0.05),
                  ex.one_hand(AssistMode.CONVENTIONAL, rim_noise_nm=0.05))


def _bench():
    """bench/accuracy.py, whose course takes the hand and the jab as arguments."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "bench" / "accuracy.py"
    spec = importlib.util.spec_from_file_location("bench_accuracy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("hand", ["right", "left"])
def test_one_hand_course_with_a_weak_riders_jabs(hand: str) -> None:
    """The same course with jabs of 3 N·m (a weak rider; the limit derived in onehand.py is
    ≈ 2 N·m), either hand. The chair starts each straight stroke from rest, so the latch
    must survive the instant after the jab when the chair is still and the torque is back
    under 1 N·m; it used to release there and the chair turned 135° along the straight.
    Same claims as the 8 N·m course; the left hand's course is the mirror image (turn to
    the right, negative heading)."""
    b = _bench()
    sign = 1.0 if hand == "right" else -1.0
    oh = b.one_hand_course(hand, 3.0)
    conv = b.one_hand_course(hand, 3.0, mode=AssistMode.CONVENTIONAL)
    mirrored = [o._replace(turn_heading_rad=sign * o.turn_heading_rad) for o in (oh, conv)]
    assert_course(*mirrored)
