# Armed at rest on the level, then equal strokes onto a 1:20 camber (right side lower):
# gravity turns the chair downhill (figs. 4.3, 4.19-4.22).
name: cross-slope
description: "armed at rest on the level, then equal strokes onto a 1:20 camber, right side lower: gravity turns the chair downhill (figs. 4.3, 4.19–4.22)"
duration_s: 31.5
seed: 104
course:
  - {length_m: 2}
  - {length_m: 100, camber_rad: 0.05}
rider:
  patterns:
    - {kind: push, peak_nm: 12, start_s: 1.5, stop_s: 21.0, cruise_m_s: 1.0}
