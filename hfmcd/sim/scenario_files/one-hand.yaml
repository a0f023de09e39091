# Armed at rest, then right hand only, holding 1.0 m/s: slow strokes turn the chair
# (2-8.5 s), then strokes with a torque-rate jab ask to go straight (figs. 6.4, 6.8, 6.9).
# The daemon starts in one-hand mode for a scenario whose name begins with "one-hand".
name: one-hand
description: "armed at rest, then right hand only: slow strokes turn the chair (2–8.5 s), strokes with a torque-rate jab ask to go straight (figs. 6.4, 6.8, 6.9)"
duration_s: 31.5
seed: 106
course:
  - {length_m: 100}
rider:
  patterns:
    - {kind: one_hand, side: right, peak_nm: 10, rise_s: 1.0, fall_s: 0.5, recovery_s: 0.6,
       start_s: 2.0, stop_s: 8.5, cruise_m_s: 1.0}
    - {kind: one_hand, side: right, peak_nm: 12, rise_s: 0.4, fall_s: 0.4, recovery_s: 0.7,
       jab_nm: 8, jab_s: 0.08, start_s: 9.5, stop_s: 25.5, cruise_m_s: 1.0}
