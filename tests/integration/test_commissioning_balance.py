"""φ0 of (4.5) through the running daemon: ``hfmcd calibrate --balance`` on the simulated
chair (virtual bus, simulated clock, the real control socket), against the plant's true φ0.

The honest setup. The ``wheelie`` scenario's rider pops the casters at 2 s, balances for
4 s and lowers them, by rim torque alone (the simulation's balance reflex): the chair needs
no motor, so the daemon stays in STANDBY with assist mode off throughout, as on a real chair
with an attendant behind it. The rider is the 75 kg one (PlantParameters.for_rider: true
φ0 = 0.1981 rad); chair.J_theta is set to that rider's value (9.65 kg·m²), as ``hfmcd
identify`` leaves it (it recovers J_θ within 0.5 %, test_commissioning_daemon.py): the torque
correction's m g l is derived from it, and the commissioning order is calibrate, identify,
balance (docs/commissioning.md). The true φ0 is only 1.9 mrad from the parameter's default
0.20, which a session leaving φ0 alone would pass; so the chair starts from a wrong guess,
0.24 rad (2.4° high), seven times the test's bound from the truth.

(The 40 kg rider cannot be set up so: its J_θ = 6.5 kg·m² is refused by the situation
classifier's fixed 100 kg mass, m r² <= J_θ; reported. Its wheelie with the 75 kg rider's
J_θ overestimates m g l by 1.8 times, beyond the 35 % the session allows for.)
"""

from __future__ import annotations

import json

import pytest

from hfmcd.ipc.client import RequestRefused
from hfmcd.params.tunables import TUNABLES
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.sensors import SensorParameters
from hfmcd.types import AssistMode, MotorMode, SafetyState

from test_commissioning_daemon import with_sensors
from test_service_support import served  # noqa: F401 - served is a fixture


def balance(s, *argv):
    rc, out, err = s.cli("calibrate", "--balance", "--json", *argv)
    return rc, json.loads(out) if out else None, err


GUESS_PHI0_RAD = 0.24


def wheelie_chair(served, mass_kg: float, **kw):
    """The wheelie scenario, calibrated by construction, with the rider of ``mass_kg``,
    chair.J_theta set to that rider's (as identified) and φ0 at a wrong guess."""
    truth = PlantParameters().for_rider(mass_kg)
    params = TUNABLES.defaults().with_changes({"chair.J_theta": truth.nominal_chair_model().J_theta,
                                               "chair.phi0_rad": GUESS_PHI0_RAD})
    s = served("wheelie", params=params, mode=AssistMode.OFF, **kw)
    with_sensors(s, SensorParameters(), truth)
    s.run_for(0.2)
    return s, truth


def test_balance_recovers_phi0_from_a_held_wheelie_and_sets_it(served, tmp_path):
    s, truth = wheelie_chair(served, 75.0, record=True)
    before = s.service.params["chair.phi0_rad"]
    assert before == GUESS_PHI0_RAD
    rc, st, err = balance(s)
    assert rc == 0, err
    assert st["kind"] == "balance" and st["state"] == "DONE"
    r = st["result"]
    phi0 = r["phi0_rad"]
    err_rad = abs(phi0["value"] - truth.phi0_rad)
    # the session's own error budget (tests/integration/test_commissioning_sim.py, the same
    # run without the bus): the observer's φ̂ bias in a held wheelie (1.3 mrad measured for
    # this rider against the plant's true pitch, 2 mrad allowed), what the guess of m g l
    # may cost of the torque correction (correction_bound_rad, 35 % of it: 3.5 mrad of a
    # 12 mrad correction here) and 4 standard errors of the batch means; and in all under
    # 6 mrad (0.34°), inside the tip-over protection's 20 mrad guard band
    tol = 0.002 + r["correction_bound_rad"] + 4.0 * phi0["std_error"]
    assert err_rad < tol and err_rad < 0.006 and r["correction_bound_rad"] < 0.004
    assert abs(before - truth.phi0_rad) > 5 * tol          # the guess would fail it
    assert phi0["windows"][0]["samples"] == 1000 and r["pitch_std_rad"] <= 0.005
    # written through the validated path, the chair never armed and no torque sent meanwhile
    assert s.service.params["chair.phi0_rad"] == phi0["value"]
    assert s.loop.core.config.tipover.phi0_rad == phi0["value"]
    assert st["applied"] == {"chair.phi0_rad": {"old": before, "new": phi0["value"]}}
    assert all(o.safety.state == SafetyState.STANDBY for o in s.outputs)
    assert all(o.motor_mode == MotorMode.DISABLED and o.torque_l_nm == o.torque_r_nm == 0.0 for o in s.outputs)
    assert s.service.run is None and s.loop.core is not s.service.last_runs["balance"]   # out of the seat
    # persisted by param save
    saved = s.ask("param.save")
    assert saved["parameters"] >= 1 and f"phi0_rad: {phi0['value']!r}" in (tmp_path / "state" /
                                                                           "params.yaml").read_text()
    # and on /params, with its source
    changes = [m for m in s.records("/params") if m["source"] == "balance"]
    assert len(changes) == 1 and changes[0]["accepted"] and set(changes[0]["changes"]) == {"chair.phi0_rad"}


def test_balance_is_refused_when_the_chair_is_not_lifted(served):
    s = served("standstill", mode=AssistMode.OFF)
    s.run_for(0.2)
    rc, st, err = balance(s, "--within", "5")
    assert rc == 1 and st["state"] == "REFUSED" and st["refusal"]["code"] == "NO_BALANCE"
    assert "no wheelie was held for a whole window" in st["refusal"]["message"] and "refused: no_balance" in err
    assert s.service.params["chair.phi0_rad"] == TUNABLES.defaults()["chair.phi0_rad"]
    # the bounds of the request name what was wrong
    for args, name in (({"timeout_s": 1.0}, "timeout_s"), ({"window_s": 0.5}, "window_s"),
                       ({"window_s": 8.0, "timeout_s": 6.0}, "timeout_s")):
        with pytest.raises(RequestRefused) as info:
            s.ask("balance", **args)
        assert info.value.code == "invalid_param" and name in info.value.message, args
    rc, _out, err = s.cli("calibrate", "--within", "5")
    assert rc == 2 and "--within is for --balance" in err


def test_a_wheelie_that_is_not_held_still_is_refused_with_its_figures(served):
    # the simulated 120 kg rider's balance reflex cannot hold the heavier chair: its wheelie
    # wanders by 0.6° with 18 N·m of mean torque (test_commissioning_sim.py); 12 s covers it
    s, _truth = wheelie_chair(served, 120.0)
    rc, st, err = balance(s, "--within", "12")
    assert rc == 1 and st["refusal"]["code"] == "NO_BALANCE"
    assert "the steadiest wheelie window had pitch std" in st["refusal"]["message"] and "N·m" in err
    assert s.service.params["chair.phi0_rad"] == GUESS_PHI0_RAD


def test_balance_needs_a_calibration(served):
    s = served("standstill", sim_calibrated=False, mode=AssistMode.OFF)
    s.run_for(0.2)
    rc, _out, err = s.cli("calibrate", "--balance")
    assert rc == 1 and "balance needs a calibration first" in err and "calibrated IMU's frame" in err
    assert s.service.run is None


def test_balance_needs_standby(served):
    s = served("standstill")
    s.armed()
    rc, _out, err = s.cli("calibrate", "--balance")
    assert rc == 1 and "balance needs STANDBY (now ACTIVE)" in err
