# Rider seated, hands off, on level ground: observer drift and calibration.
name: standstill
description: "rider seated, hands off, level: observer drift and calibration"
duration_s: 20
seed: 100
course:
  - {length_m: 100}
rider: {hands: none}
