# Level, uphill, level, downhill, cross slope, one-hand, wheelie. The parts are timed for
# the assisted chair (tests/integration/test_closed_loop_tour.py): at its riders' speeds it
# reaches the hill at about 15 s, the descent at about 26 s (the hill part's strokes end at
# 24 s, then the rider holds 0.6 m/s), the camber at about 54 s and leaves it before the
# one-hand part (72 s), which spins the chair in CONVENTIONAL mode on level ground. The hill
# strokes are harder than the uphill scenario's (27 against 25 N·m) and run on over the crest
# at 1.1 m/s. Each part's times count from its own at_s.
name: tour
description: "level, uphill, level, downhill, cross slope, one-hand, wheelie (held, without the wheelie scenario's hard push)"
duration_s: 118
seed: 107
course:
  - {length_m: 15}
  - {length_m: 5, slope_rad: 0.05}
  - {length_m: 6}
  - {length_m: 12, slope_rad: -0.05}
  - {length_m: 6}
  - {length_m: 20, camber_rad: 0.05}
  - {length_m: 100}
rider:
  sequence:
    - {at_s: 0, kind: push, peak_nm: 18, start_s: 1.0, stop_s: 14, variability: 0.1,
       seed: 11, cruise_m_s: 1.2}
    - {at_s: 14, kind: push, peak_nm: 27, push_s: 0.5, recovery_s: 0.45, stop_s: 10,
       lean_rad: -0.08, base_lean_rad: -0.12, variability: 0.1, seed: 12, cruise_m_s: 1.1}
    - {at_s: 24, kind: push, peak_nm: 12, stop_s: 22, lean_rad: 0.0, cruise_m_s: 0.6}
    - {at_s: 46, kind: push, peak_nm: 12, stop_s: 24, cruise_m_s: 1.0}
    - at_s: 72
      patterns:
        - {kind: one_hand, side: right, peak_nm: 10, rise_s: 1.0, fall_s: 0.5,
           recovery_s: 0.6, start_s: 2.0, stop_s: 8.5, cruise_m_s: 1.0}
        - {kind: one_hand, side: right, peak_nm: 12, rise_s: 0.4, fall_s: 0.4,
           recovery_s: 0.7, jab_nm: 8, jab_s: 0.08, start_s: 9.5, stop_s: 25.5,
           cruise_m_s: 1.0}
    - {at_s: 98, kind: wheelie, start_s: 2.0, lift_s: 0.5, hold_s: 4.0, lower_s: 1.5}
