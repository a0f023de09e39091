"""Forward disturbance attenuation (fig. 4.5, (4.1)) in closed loop with a linear chair.

The plant J θ̈ + B θ̇ = τ_known + τ_fb + d_θ (referred to the mean wheel angle, τ = τ_l + τ_r)
is ZOH-discretised in the test; the gravity torque of an uphill with grade γ is
d_θ = −m g r sin γ (DESIGN.md: uphill gives d_θ < 0).

Tolerances: steady states — ZOH and Tustin keep DC gains, and each run lasts at least 20
closed-loop time constants, so the transient is below e^{−20} ≈ 2e-9: 1e-6 relative.
Transients — the sampled loop lags the continuous one by about half a sample (see
test_impedance.py), so one sample of the largest slope bounds the difference.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.control.attenuation import ForwardAttenuation, ForwardAttenuationConfig
from hfmcd.control.discrete import DiscreteSS
from hfmcd.errors import ParameterError
from hfmcd.types import GRAVITY_M_S2, ChairModel

DT = 0.002
CHAIR = ChairModel()
MASS_KG = 100.0


def gravity_torque(grade: float) -> float:
    """d_θ on a slope of the given grade (rise/run), N·m, negative uphill."""
    return -MASS_KG * GRAVITY_M_S2 * CHAIR.wheel_radius_m * math.sin(math.atan(grade))


def run(cfg, d, known=None, J=CHAIR.J_theta, B=CHAIR.B_theta, seconds=None):
    """Closed loop; returns velocities, feedback torques and the outputs of the last tick."""
    ctrl = ForwardAttenuation(cfg, DT) if cfg is not None else None
    tc = (J + (cfg.J_d if cfg else 0.0)) / (B + (cfg.B_d if cfg else 0.0))
    n = int((seconds if seconds is not None else 20.0 * tc) / DT)
    known = np.zeros(n) if known is None else known
    plant = DiscreteSS(A=((-B / J,),), B=((1.0 / J,),), C=((1.0,),), D=((0.0,),), dt=DT, method="zoh")
    x, s = (0.0,), (ctrl.initial_state() if ctrl else None)
    w, u, out = np.empty(n), np.empty(n), None
    for k in range(n):
        w[k] = x[0]
        if ctrl:
            s, out = ctrl.step(s, float(known[k]), x[0])
            u[k] = out.torque_nm
        else:
            u[k] = 0.0
        x, _ = plant.step(x, float(known[k]) + u[k] + d)
    return w, u, out


@pytest.mark.parametrize("B_d,J_d", [(20.0, 0.0), (10.0, 0.0), (40.0, 5.0)])
@pytest.mark.parametrize("plant", [(CHAIR.J_theta, CHAIR.B_theta), (11.0, 1.6)],
                         ids=["nominal", "heavier-rider"])
def test_uphill_roll_back_is_gravity_over_B_plus_B_d(B_d, J_d, plant):
    """Fig. 4.9's headline: no rider torque on a 5 % uphill, steady roll-back d/(B + B_d)."""
    J, B = plant
    d = gravity_torque(0.05)
    cfg = ForwardAttenuationConfig(B_d=B_d, J_d=J_d)
    w, u, out = run(cfg, d, J=J, B=B)
    expected = d / (B + B_d)          # B of the real chair: the model need not be right
    assert expected < 0               # it rolls back ...
    assert w[-1] == pytest.approx(expected, rel=1e-6)
    # ... and the controller supplies the added damping's share of the holding torque
    assert u[-1] == pytest.approx(-B_d * expected, rel=1e-6)
    assert out.torque_l_nm == out.torque_r_nm == pytest.approx(u[-1] / 2)
    # without the controller the chair is already rolling back faster after 2 s, and
    # would keep accelerating towards d/B (not simulated: 20 J/B is minutes)
    w0, _, _ = run(None, d, J=J, B=B, seconds=2.0)
    assert w0[-1] < 1.5 * expected


def test_downhill_is_slowed_not_stopped():
    """Fig. 4.10: on a downhill the chair runs on at a constant, damped velocity."""
    d = -gravity_torque(0.05)         # downhill: gravity pushes forward
    cfg = ForwardAttenuationConfig()
    w, u, _ = run(cfg, d)
    assert w[-1] == pytest.approx(d / (CHAIR.B_theta + cfg.B_d), rel=1e-6)
    assert u[-1] < 0                  # braking


def test_response_time_is_set_by_J_plus_J_d():
    d = gravity_torque(0.05)
    times = []
    for J_d in (0.0, 10.0):
        cfg = ForwardAttenuationConfig(J_d=J_d)
        w, _, _ = run(cfg, d)
        tau_cl = (CHAIR.J_theta + J_d) / (CHAIR.B_theta + cfg.B_d)
        k63 = int(np.argmax(w <= (1 - math.exp(-1)) * w[-1]))
        times.append(k63 * DT)
        # The J_d term is filtered at ω_f = 30 rad/s, 1/(τ_cl·ω_f) ≤ 8 % of the bandwidth:
        # the time constant is (J + J_d)/(B + B_d) within 2 × that.
        assert k63 * DT == pytest.approx(tau_cl, rel=max(2.0 / (tau_cl * cfg.derivative_cutoff_rad_s), 2 * DT / tau_cl))
    assert times[1] > times[0]
    # J_d = 0: the closed form exp(−t/τ_cl), within one sample of the largest slope
    cfg = ForwardAttenuationConfig()
    w, _, _ = run(cfg, d)
    tau_cl = CHAIR.J_theta / (CHAIR.B_theta + cfg.B_d)
    t = np.arange(len(w)) * DT
    wc = d / (CHAIR.B_theta + cfg.B_d) * (1.0 - np.exp(-t / tau_cl))
    assert np.max(np.abs(w - wc)) <= DT * abs(d) / CHAIR.J_theta


def test_no_feedback_when_the_chair_behaves_like_its_model():
    """A rider's push on level ground is not resisted: the nominal model predicts it."""
    n = 2000
    known = np.zeros(n)
    known[:500] = 30.0                # 1 s push of 30 N·m (both rims), then coasting
    _, u, _ = run(ForwardAttenuationConfig(J_d=2.0), 0.0, known=known, seconds=n * DT)
    assert np.max(np.abs(u)) < 1e-9   # round-off only


def test_leash_caps_the_torque_when_blocked():
    cfg = ForwardAttenuationConfig(B_d=20.0, max_error_rad_s=3.0)
    ctrl = ForwardAttenuation(cfg, DT)
    s = ctrl.initial_state()
    for _ in range(5000):             # rider pushes 40 N·m for 10 s against a kerb
        s, out = ctrl.step(s, 40.0, 0.0)
    assert out.torque_nm == pytest.approx(60.0)


@pytest.mark.parametrize("field,value", [("B_d", -1.0), ("J_d", -0.1), ("J_n", -9.2),
                                         ("B_n", -1.0), ("max_error_rad_s", 0.0)])
def test_bad_parameters_are_refused_by_name(field, value):
    with pytest.raises(ParameterError) as e:
        ForwardAttenuationConfig(**{field: value})
    assert e.value.name == field


def test_from_chair_and_dt_bound():
    cfg = ForwardAttenuationConfig.from_chair(ChairModel(J_theta=12.0, B_theta=2.0), B_d=30.0)
    assert (cfg.J_n, cfg.B_n, cfg.B_d) == (12.0, 2.0, 30.0)
    with pytest.raises(ParameterError) as e:
        ForwardAttenuation(ForwardAttenuationConfig(B_d=3000.0), DT)   # pole ≈ 326 rad/s
    assert e.value.name == "dt"
