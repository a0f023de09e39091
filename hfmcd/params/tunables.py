"""The declared list of every tunable (layer L0): the single source for the YAML file, the
control socket, ``hfmcd param list`` and the README's parameter table.

Names are ``group.name``; units are SI. ``When`` says when a change is accepted:
LIVE at any tick boundary, STANDBY only while no assist is armed (the change rebuilds a
block's discretisation or its meaning would jump under the rider), RESTART at start only.
"""

from __future__ import annotations

from hfmcd.params.schema import ParamSpec, Schema, When

L, S, R = When.LIVE, When.STANDBY, When.RESTART


def _p(name: str, type_: type, default, lo, hi, unit: str, description: str, when: When = S,
       min_exclusive: bool = False) -> ParamSpec:
    return ParamSpec(name, type_, default, lo, hi, unit, description, name.split(".")[0], when, min_exclusive)


TUNABLES = Schema([
    # loop and bus ------------------------------------------------------------------------
    _p("loop.rate_hz", float, 500.0, 50.0, 1000.0, "Hz", "control loop rate; refused above what the bus bitrate carries (hfmcd dbc load)", R),
    _p("loop.overrun_fraction", float, 0.5, 0.05, 1.0, "", "a period starting later than this fraction of a period counts as an overrun", R),
    _p("realtime.sched_fifo_priority", int, 0, 0, 99, "", "SCHED_FIFO priority of the loop (0: the default scheduler); needs CAP_SYS_NICE", R),
    _p("realtime.lock_memory", bool, False, None, None, "", "mlockall the daemon's memory; needs CAP_IPC_LOCK", R),
    _p("realtime.cpu", int, -1, -1, 1023, "", "pin the loop to this CPU (-1: any)", R),
    _p("realtime.cpu_dma_latency_us", int, -1, -1, 10000, "µs", "hold /dev/cpu_dma_latency at this value (-1: off; 0 keeps the CPU awake)", R),
    _p("realtime.gc_freeze", bool, True, None, None, "", "freeze the garbage collector's start-up objects and collect rarely", R),
    _p("bus.bitrate", int, 1_000_000, 125_000, 1_000_000, "bit/s", "CAN bitrate the bus runs at (for the bus-load check)", R),
    _p("bus.health_timeout_s", float, 0.35, 0.05, 2.0, "s", "motor health frames (10 Hz) older than this are stale", R),
    _p("record.max_total_mb", int, 2048, 16, 10_000_000, "MiB", "records kept at most: the oldest finished ones are deleted beyond it (docs/record.md)", R),
    _p("record.max_age_days", float, 30.0, 0.01, 3650.0, "days", "finished records older than this are deleted (docs/record.md)", R),
    # chair model -------------------------------------------------------------------------
    _p("chair.wheel_radius_m", float, 0.30, 0.1, 0.5, "m", "drive wheel radius r"),
    _p("chair.track_m", float, 0.56, 0.3, 1.0, "m", "distance between the drive wheels"),
    _p("chair.J_theta", float, 9.2, 0.5, 50.0, "kg·m²", "forward inertia referred to the mean wheel angle (3.7)"),
    _p("chair.B_theta", float, 1.0, 0.0, 20.0, "N·m·s/rad", "forward viscous loss referred to the mean wheel angle (3.7)"),
    _p("chair.J_yaw", float, 4.29, 0.2, 50.0, "kg·m²", "yaw inertia referred to θ_r − θ_l"),
    _p("chair.B_yaw", float, 1.0, 0.0, 20.0, "N·m·s/rad", "yaw viscous loss referred to θ_r − θ_l"),
    _p("chair.J_phi", float, 25.4, 1.0, 200.0, "kg·m²", "body pitch inertia about the axle (3.8)"),
    _p("chair.B_phi", float, 5.0, 0.0, 100.0, "N·m·s/rad", "body pitch damping (3.8)"),
    _p("chair.phi0_rad", float, 0.20, 0.02, 0.5, "rad", "pitch at which the centre of gravity is above the axle (4.5)"),
    _p("chair.encoder_counts_per_rev", int, 4096, 16, 65535, "counts", "motor encoder counts per wheel revolution"),
    _p("chair.wheel_inertia_kg_m2", float, 0.20, 0.0, 2.0, "kg·m²", "both drive wheels' own inertia about the axle: J_theta = (M+m) r² + this gives the mass the slope detection uses"),
    # calibration (hfmcd calibrate; docs/commissioning.md) ----------------------------------
    _p("imu.pitch_gyro_bias_rad_s", float, 0.0, -0.1, 0.1, "rad/s", "calibrated pitch gyro bias, subtracted before the observer"),
    _p("imu.yaw_gyro_bias_rad_s", float, 0.0, -0.1, 0.1, "rad/s", "calibrated yaw gyro bias, subtracted"),
    _p("imu.mount_pitch_rad", float, 0.0, -0.5, 0.5, "rad", "effective IMU mounting pitch (x offset folded in): a_x, a_z rotated by −m"),
    _p("imu.accel_z_offset_m_s2", float, 0.0, -0.5, 0.5, "m/s²", "accelerometer z offset, removed before the rotation"),
    _p("rim.offset_l_nm", float, 0.0, -5.0, 5.0, "N·m", "left rim sensor zero offset, subtracted"),
    _p("rim.offset_r_nm", float, 0.0, -5.0, 5.0, "N·m", "right rim sensor zero offset, subtracted"),
    _p("calibration.done", bool, False, None, None, "", "the imu.* and rim.* values come from a calibration; without it (or the override) no assist"),
    _p("calibration.override", bool, False, None, None, "", "allow the assist without a calibration (the operator's explicit choice)"),
    # observer (3.18), (3.19) --------------------------------------------------------------
    _p("observer.Q_theta_dot", float, 1e-4, 0.0, 1e6, "(rad/s²)²·s", "process noise on θ̈ (3.18)"),
    _p("observer.Q_phi_dot", float, 1e-4, 0.0, 1e6, "(rad/s²)²·s", "process noise on φ̈ (3.18)"),
    _p("observer.Q_phi", float, 1e-5, 0.0, 1e3, "(rad/s)²·s", "process noise on φ (3.18)"),
    _p("observer.Q_d_theta", float, 1e3, 0.0, 1e8, "(N·m/s)²·s", "random-walk density of d_θ (3.18)"),
    _p("observer.Q_d_phi", float, 1e3, 0.0, 1e8, "(N·m/s)²·s", "random-walk density of d_φ (3.18)"),
    _p("observer.R_gyro", float, 0.005 ** 2, 1e-12, 1.0, "(rad/s)²", "gyro noise variance (3.19)", S, True),
    _p("observer.R_acc", float, 0.05 ** 2, 1e-12, 10.0, "(m/s²)²", "accelerometer noise variance (3.19)", S, True),
    _p("observer.dob_cutoff_rad_s", float, 50.0, 1.0, 250.0, "rad/s", "reaction torque observer cut-off g (figs. 5.6/5.7)"),
    # assist: conventional feedforward (4.2)–(4.4) -----------------------------------------
    _p("assist.default_mode", int, 0, 0, 3, "", "assist mode at start: 0 off, 1 conventional, 2 sensorless, 3 one-hand", R),
    _p("assist.hill_hold", bool, True, None, None, "", "hands off and slow, the motors hold the chair where it stops (no creep, no roll-back on a ramp)"),
    _p("feedforward.alpha", float, 1.5, 0.0, 3.0, "", "assist ratio α: motor torque per rim torque (1.1)", L),
    _p("feedforward.alpha_max", float, 2.0, 0.1, 3.0, "", "largest assist ratio; α_max of (4.7)"),
    _p("feedforward.tau_fast_s", float, 0.08, 0.005, 2.0, "s", "assist time constant while the push rises (4.3)"),
    _p("feedforward.tau_slow_s", float, 1.0, 0.005, 5.0, "s", "assist time constant while the push is let go (4.3)"),
    # tip-over (4.6), (4.7) ---------------------------------------------------------------
    _p("tipover.enabled", bool, True, None, None, "", "scale the assist by the tip-over ratio of (4.7)"),
    _p("tipover.beta_s", float, 0.28, 0.001, 5.0, "s", "β of (4.7): how fast the assist falls with the pitch rate"),
    _p("tipover.guard_band_rad", float, 0.02, 0.001, 0.2, "rad", "margin φ0 − φ̂ below which (4.7) ramps to zero"),
    # forward disturbance attenuation (4.1), fig. 4.5 ------------------------------------
    _p("attenuation.enabled", bool, True, None, None, "", "velocity-type impedance against gravity on slopes (fig. 4.5)"),
    _p("attenuation.J_d", float, 0.0, 0.0, 50.0, "kg·m²", "J_d of the attenuation impedance J_d s + B_d"),
    _p("attenuation.B_d", float, 20.0, 0.0, 200.0, "N·m·s/rad", "B_d of the attenuation impedance: roll-back speed is gravity/(B + B_d)", L),
    # lateral rejection (4.9)–(4.13) -----------------------------------------------------
    _p("lateral.type", int, 1, 0, 2, "", "lateral disturbance rejection: 0 none, 1 force type, 2 position type"),
    _p("lateral.force_tau_s", float, 0.1, 0.005, 5.0, "s", "force type: disturbance observer time constant"),
    _p("lateral.K_P", float, 100.0, 0.0, 2000.0, "N·m/rad", "position type: stiffness on the heading error"),
    _p("lateral.K_D", float, 28.0, 0.0, 500.0, "N·m·s/rad", "position type: damping on the heading-rate error"),
    _p("lateral.max_torque_nm", float, 40.0, 0.0, 80.0, "N·m", "largest lateral correction torque"),
    # torque-sensorless power assist (5.2), fig. 5.7 -------------------------------------
    _p("sensorless.J_M", float, 1.5, 0.01, 50.0, "kg·m²", "target impedance inertia J_M (per wheel)"),
    _p("sensorless.B_M", float, 0.16, 0.001, 50.0, "N·m·s/rad", "target impedance damping B_M (per wheel)"),
    _p("sensorless.A", float, 10.0, 0.01, 500.0, "N·m·s/rad", "velocity loop gain A (per wheel)"),
    _p("sensorless.J_n", float, 4.6, 0.01, 50.0, "kg·m²", "nominal wheel inertia J_n; must satisfy (5.15)"),
    _p("sensorless.B_n", float, 0.5, 0.0, 20.0, "N·m·s/rad", "nominal wheel damping B_n; must satisfy (5.15)"),
    _p("sensorless.v_ref_rad_s", float, 0.0, -5.0, 5.0, "rad/s", "velocity reference r of (5.4) per wheel (0: pure assist); refused with B_M > B_real_min, where stopping the chair would take more than an uncontrolled one's torque (5.6)"),
    # one-hand propulsion (6.1) ----------------------------------------------------------
    _p("onehand.hand", int, 1, 0, 1, "", "the hand that propels: 0 left, 1 right"),
    _p("onehand.beta_s_per_nm", float, 1.0, 0.001, 100.0, "s/N·m", "sigmoid slope of (6.1)"),
    _p("onehand.derivative_time_constant_s", float, 0.06, 0.002, 0.5, "s", "filter of the torque-rate derivative in (6.1); |1/τ|·dt must stay ≤ 0.5"),
    _p("onehand.rate_threshold_nm_s", float, 20.0, 0.0, 1000.0, "N·m/s", "torque rate at the sigmoid's centre (6.1)"),
    # limits -----------------------------------------------------------------------------
    _p("limits.max_torque_nm", float, 30.0, 1.0, 50.0, "N·m", "largest motor torque per wheel", L),
    _p("limits.max_torque_rate_nm_s", float, 300.0, 10.0, 5000.0, "N·m/s", "largest motor torque rate per wheel", L),
    # safety (DESIGN.md section 6) ---------------------------------------------------------
    _p("safety.overspeed_m_s", float, 6.0 / 3.6, 0.3, 2.5, "m/s", "assist withheld above this speed (6 km/h)", L),
    _p("safety.downhill_speed_m_s", float, 1.3, 0.2, 2.5, "m/s", "controlled stop when going downhill faster; the descent brake holds the chair below it (two hystereses lower)", L),
    _p("safety.tip_margin_rad", float, 0.0, -0.15, 0.1, "rad", "predicted nose-up pitch, relative to the balance point chair.phi0_rad, that trips the tip-over zone (negative: before it)", L),
    _p("safety.tip_pitch_rate_rad_s", float, 3.0, 0.2, 10.0, "rad/s", "nose-up pitch rate that cuts the torque", L),
    _p("safety.stale_periods", int, 3, 1, 50, "periods", "periods without a valid sample before a node is stale"),
    _p("safety.startup_s", float, 1.0, 0.1, 30.0, "s", "all nodes fresh and standing still this long before ACTIVE"),
    _p("safety.safe_stop_ramp_s", float, 0.5, 0.05, 5.0, "s", "assist ramp to zero in SAFE_STOP"),
    _p("safety.overrun_stop_count", int, 5, 1, 1000, "periods", "consecutive loop overruns that stop the assist"),
    _p("safety.overrun_fault_count", int, 20, 2, 10000, "periods", "consecutive loop overruns that latch a fault"),
    _p("safety.voltage_low_v", float, 22.0, 10.0, 60.0, "V", "supply voltage below which the assist derates"),
    _p("safety.voltage_critical_v", float, 20.0, 10.0, 60.0, "V", "supply voltage below which the assist stops"),
    _p("safety.temp_high_c", float, 70.0, 20.0, 150.0, "°C", "motor temperature above which the assist derates"),
    _p("safety.temp_critical_c", float, 85.0, 20.0, 150.0, "°C", "motor temperature above which the assist stops"),
    _p("safety.rim_disagree_nm", float, 6.0, 1.0, 100.0, "N·m", "rim torque against its witness (the wheel's reaction-torque observer): tolerated difference per wheel, plus rim_disagree_rel of the witness"),
    _p("safety.rim_disagree_rel", float, 0.3, 0.0, 2.0, "", "part of the witness's torque added to the tolerated rim disagreement (the observer's lag grows with the torque)"),
    _p("safety.rim_disagree_budget_nm_s", float, 0.8, 0.05, 20.0, "N·m·s", "accumulated rim disagreement beyond its tolerance that stops the assist (larger disagreements accumulate faster)"),
])
