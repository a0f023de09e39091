"""Chapter 5's torque-sensorless assist in closed loop (figs. 5.9, 5.11, 5.18; (5.2),
(5.6), (5.11), (5.15)).

Per wheel the real J, B are the simulated chair's, J_theta/2 = 4.6 kg·m² and B_theta/2 =
0.5 N·m·s/rad (docs/architecture.md: each wheel carries half of the model referred to the
mean wheel angle); the design is the project's default (J_M 1.5, B_M 0.16, A 10; K'·B = 3)
unless a test says otherwise.
"""

from __future__ import annotations

import math

from hfmcd.control.metrics import assist_metrics
from hfmcd.sim import experiments as ex

J, B = 4.6, 0.5


def test_the_same_strokes_run_faster_with_the_assist() -> None:
    """Fig. 5.9 / 5.20: the same five 15 N·m strokes with the motors on (SENSORLESS) and off.
    The text: "almost two times bigger". Bound from (5.2): the ratio of the assisted to the
    bare wheel's velocity gain, |(Js + B)(J_M s + B_M + A)/((Js + B + A)(J_M s + B_M))|, is
    K'·B = 3.02 at DC and 1.38 at the strokes' 1 Hz; the mean speed over the strokes holds
    both (the strokes' mean and their fundamental), so its ratio must lie between the two
    (measured 2.5). The Coulomb rolling loss, which the observer sees and the assist also
    amplifies, can only pull it down, not below the 1 Hz gain."""
    r = ex.sensorless_strokes("default")
    s = 2j * math.pi * 1.0
    hf = abs((J * s + B) * (1.5 * s + 0.16 + 10) / ((J * s + B + 10) * (1.5 * s + 0.16)))
    ratio = r.mean_with_m_s / r.mean_without_m_s
    assert abs(hf - 1.38) < 0.01 and abs(r.dc_assist_ratio - 3.02) < 0.01
    assert hf < ratio < r.dc_assist_ratio
    assert r.peak_with_m_s > 1.5 * r.peak_without_m_s


def test_stopping_force_ratio_and_door_ratio() -> None:
    """(5.6): with the velocity reference v_ref the stopping torque is A B_M/(B_M + A) per
    rad/s of v_ref; against the uncontrolled wheel at the same free speed it shrinks by
    B_M (B + A)/(B (B_M + A)) (DESIGN.md section 5). Block-level fig. 5.7 on the simulator
    without Coulomb loss (the core passes no v_ref). Tolerance 1e-3 relative: the slow mode
    is left after 8 τ_l with e⁻⁸ = 3.4e-4 of the step (its coefficient in (5.9) is ~1), the
    ZOH plant, the exact observer inversion and Tustin all keep the DC gain; measured 2e-4."""
    r = ex.stopping_force("default")
    assert abs(r.stop_per_ref_measured / r.stop_per_ref_formula - 1.0) < 1e-3
    assert abs(r.door_ratio_measured / r.door_ratio_formula - 1.0) < 1e-3


def test_jerk_peak_is_that_of_the_bare_wheel_not_of_an_amplifier() -> None:
    """(5.10), (5.11): after a step of rider torque the jerk peak is K' τ_h/(τ_b' τ_l) =
    1/J, the bare wheel's, whereas an amplifier K'/(τ_b' s + 1) with the same DC gain has
    K'/τ_b' (55 times more). On the simulator, a 4 N·m push rising over 0.1 s (raised
    cosine): the measured peak within 15 % of the third-order loop's (the observer's
    filter included) driven by the same push — what is left after the 50 ms smoothing of
    the command noise (A times the speed estimate's) and the 4 ms motor lag is a few
    per cent; measured 1.6 % — within 20 % of the bare wheel's, and under a twentieth of
    the amplifier's."""
    r = ex.jerk_step("default")
    assert abs(r.assisted / r.model_observer - 1.0) < 0.15
    assert abs(r.assisted / r.unassisted - 1.0) < 0.2
    assert r.assisted < 0.05 * r.amplifier
    m = assist_metrics(J, B, 1.5, 0.16, 10.0)
    assert abs(m.jerk_peak - 1.0 / J) < 1e-12


def test_modelling_error_inside_the_bound_is_stable_and_weaker_below_the_real_values() -> None:
    """Fig. 5.18's sweep (J_n over 0.42–2.1 J, B_n over 0.1–1.3 B), the corners of it:

    - J_n = 2.08 J lies beyond (5.15) for the lightest real wheel: refused at construction,
      the error naming J_n and the bound (the loop would be unstable, (5.15));
    - inside the bound every point's third-order loop is stable (Routh, the real J, B) and
      the closed-loop runs are bounded: the strokes' peak under 2 m/s;
    - "the assistance performance becomes worse when the nominal values are less": the
      mean speed over the strokes falls when J_n or B_n is below the real value (measured
      0.33 and 0.58 against 0.80 m/s), by more than 10 %;
    - larger nominal values, up to the bound, assist more (the text's "rapid")."""
    nominal = ex.modelling_error(1.0, 1.0)
    small_j = ex.modelling_error(0.42, 1.0)
    small_b = ex.modelling_error(1.0, 0.1)
    large = ex.modelling_error(1.3, 1.3)
    beyond = ex.modelling_error(2.08, 1.0)
    assert beyond.refused.startswith("J_n = ") and "(5.15)" in beyond.refused
    assert not beyond.stable_model
    for p in (nominal, small_j, small_b, large):
        assert p.refused == "" and p.stable_model and p.peak_m_s < 2.0
    assert small_j.mean_m_s < 0.9 * nominal.mean_m_s
    assert small_b.mean_m_s < 0.9 * nominal.mean_m_s
    assert large.mean_m_s > nominal.mean_m_s
