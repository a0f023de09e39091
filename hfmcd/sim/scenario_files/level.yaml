# Push strokes on level ground (fig. 5.14), then coasting to rest. The rider holds an
# everyday 1.2 m/s, 0.47 m/s below the overspeed derate (6 km/h).
name: level
description: "push strokes (fig. 5.14) for 19 s, then coasting to rest"
duration_s: 30
seed: 101
course:
  - {length_m: 100}
rider:
  patterns:
    - {kind: push, peak_nm: 18, start_s: 1.0, stop_s: 20, variability: 0.1, seed: 1,
       cruise_m_s: 1.2}
