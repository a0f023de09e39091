# Armed at rest on the level, then onto a 1:20 ramp (0.05 rad) with hard strokes leaning
# forward, holding 1.0 m/s; at 23.5 s the rider lets go and the chair rolls back (fig. 4.9).
name: uphill
description: "armed at rest on the level, onto a 1:20 ramp, hard strokes leaning forward; at 23.5 s the rider lets go and the chair rolls back (fig. 4.9)"
duration_s: 31.5
seed: 102
course:
  - {length_m: 3}
  - {length_m: 60, slope_rad: 0.05}
  - {length_m: 50}
rider:
  patterns:
    - {kind: push, peak_nm: 25, push_s: 0.5, recovery_s: 0.45, start_s: 2.0, stop_s: 23.5,
       lean_rad: -0.08, base_lean_rad: -0.12, variability: 0.1, seed: 2, cruise_m_s: 1.0}
