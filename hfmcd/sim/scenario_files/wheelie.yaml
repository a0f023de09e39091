# A wheelie balanced for 4 s from 2 s, then lowered. The push at 13 s: 26 N·m a rim, 52 N·m
# in all, 1.5 τ* of the default chair (τ* ≈ 34.5 N·m, docs/simulator.md), the plant tests'
# hard push: the casters lift for 0.35 s, to 0.046 rad, without assist.
name: wheelie
description: "wheelie balanced for 4 s from 2 s, lowered; a hard push at 13 s lifts the casters briefly without assist (fig. 4.8 zone B, fig. 3.14); assisted, it reaches the tip-over zone C"
duration_s: 20
seed: 105
course:
  - {length_m: 100}
rider:
  patterns:
    - {kind: wheelie, start_s: 2.0, lift_s: 0.5, hold_s: 4.0, lower_s: 1.5}
    - {kind: push, peak_nm: 26, push_s: 0.3, recovery_s: 0.0, start_s: 13.0, stop_s: 13.1,
       lean_rad: 0.0}
