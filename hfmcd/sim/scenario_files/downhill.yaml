# Parked on the level with the casters' chord point 0.12 m short of the crest's blend (the
# level ends at 0.6 m, its blend begins at 0.35 m, the chord point is 0.23 m ahead of the
# rear wheels): two strokes roll it over (at about 4.7 s unassisted), hands off, then
# braking grips holding 0.6 m/s, 0.26 m/s below the downhill clear speed (fig. 4.10).
name: downhill
description: "armed at rest on the level, two strokes to the crest of a 1:20 ramp, over it hands off, braking grips from 8 s (fig. 4.10)"
duration_s: 31.5
seed: 103
course:
  - {length_m: 0.6}
  - {length_m: 60, slope_rad: -0.05}
  - {length_m: 50}
rider:
  patterns:
    - {kind: push, peak_nm: 15, start_s: 1.5, stop_s: 3.5, cruise_m_s: 0.5}
    - {kind: push, peak_nm: 12, push_s: 0.6, recovery_s: 0.6, start_s: 8.0, stop_s: 29.0,
       lean_rad: 0.0, variability: 0.1, seed: 3, braking: true, cruise_m_s: 0.6}
