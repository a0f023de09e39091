"""Drive: motor torque limit and lag, winding heat, battery charge and voltage."""

from __future__ import annotations

import math

import pytest

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import DriveParameters, drive_step, initial_drive

DT = 0.001


def run(p, st, seconds, cmd_l, cmd_r, rate_l=0.0, rate_r=0.0):
    for _ in range(round(seconds / DT)):
        st = drive_step(p, st, cmd_l, cmd_r, rate_l, rate_r, DT)
    return st


def test_applied_torque_follows_the_command_with_the_current_loop_lag():
    # ZOH of a first-order lag is exact: after one time constant 1 − e^(−1) of the step
    p = DriveParameters(time_constant_s=0.004)
    st = run(p, initial_drive(p), 0.004, 10.0, -10.0)
    assert st.applied_l_nm == pytest.approx(10.0 * (1.0 - math.exp(-1.0)), rel=1e-12)
    assert st.applied_r_nm == pytest.approx(-10.0 * (1.0 - math.exp(-1.0)), rel=1e-12)


def test_command_is_limited_to_the_motor_torque_limit():
    p = DriveParameters(torque_max_nm=30.0)
    st = run(p, initial_drive(p), 0.1, 100.0, -100.0)
    assert st.applied_l_nm == pytest.approx(30.0, rel=1e-9)
    assert st.applied_r_nm == pytest.approx(-30.0, rel=1e-9)


def test_winding_heats_at_i_squared_r_over_c():
    # at constant current the start of the thermal response is i² R / C (ambient, no loss yet)
    p = DriveParameters(time_constant_s=0.0)
    st = run(p, initial_drive(p), 1.0, 24.0, 0.0)
    current = 24.0 / p.torque_constant_nm_a
    rate = current ** 2 * p.winding_resistance_ohm / p.thermal_capacity_j_k
    # over 1 s the cooling term is (ΔT/R_th)/C ≈ 1e-4 of the heating: 1e-3 tolerance
    assert st.temp_l_c - p.ambient_c == pytest.approx(rate * 1.0, rel=1e-3)
    assert st.temp_r_c == pytest.approx(p.ambient_c)


def test_battery_charge_falls_with_the_delivered_power_and_regeneration_returns_it():
    p = DriveParameters(time_constant_s=0.0)
    st0 = initial_drive(p, charge_fraction=0.5)
    motoring = run(p, st0, 10.0, 20.0, 20.0, 5.0, 5.0)
    braking = run(p, st0, 10.0, -20.0, -20.0, 5.0, 5.0)
    idle = run(p, st0, 10.0, 0.0, 0.0)
    # mechanical power 2 · 20 N·m · 5 rad/s = 200 W plus copper loss over ≈ 24.5 V
    i_expected = (200.0 + 2 * (20.0 / p.torque_constant_nm_a) ** 2 * p.winding_resistance_ohm
                  ) / motoring.supply_voltage_v + p.quiescent_current_a
    used = st0.charge_ah - motoring.charge_ah
    # the supply voltage changes by < 1 % over the run: 2 % on the charge used
    assert used == pytest.approx(i_expected * 10.0 / 3600.0, rel=0.02)
    assert braking.charge_ah > st0.charge_ah > idle.charge_ah > motoring.charge_ah
    assert motoring.supply_voltage_v < idle.supply_voltage_v < braking.supply_voltage_v


def test_empty_battery_gives_no_torque_and_no_voltage():
    p = DriveParameters(time_constant_s=0.0)
    st = run(p, initial_drive(p, charge_fraction=0.0), 0.01, 20.0, 20.0)
    assert st.applied_l_nm == 0.0 and st.applied_r_nm == 0.0 and st.supply_voltage_v == 0.0


def test_a_depleting_battery_loses_voltage_then_cuts_off():
    p = DriveParameters(battery_capacity_ah=0.05, time_constant_s=0.0)   # ≈ 20 s at 9 A
    st = initial_drive(p, charge_fraction=1.0)
    volts = []
    for _ in range(60):
        st = run(p, st, 1.0, 20.0, 20.0, 5.0, 5.0)
        volts.append(st.supply_voltage_v)
    assert volts[0] > volts[10] > volts[20]
    assert volts[-1] == 0.0 and st.applied_l_nm == 0.0


@pytest.mark.parametrize("field, value", [("torque_max_nm", 0.0), ("battery_capacity_ah", -1.0),
                                          ("time_constant_s", -0.001)])
def test_bad_drive_parameters_are_named(field, value):
    with pytest.raises(ParameterError) as err:
        DriveParameters(**{field: value})
    assert err.value.name == field


def test_empty_voltage_must_be_below_full():
    with pytest.raises(ParameterError, match="battery_empty_v"):
        DriveParameters(battery_empty_v=26.0, battery_full_v=25.0)
