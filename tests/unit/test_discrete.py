"""DiscreteTF / DiscreteSS against closed forms and independent references (scipy)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from hfmcd.control.discrete import (
    DEFAULT_MAX_ROOT_DT,
    DiscreteSS,
    DiscreteTF,
    check_root_bound,
    first_order_lowpass,
    lead_lag,
)
from hfmcd.errors import ParameterError

DT = 0.002
# Round-off: every step does a handful of float operations on O(1) numbers, errors of a few
# ulp (1e-16) that the stable recursion does not amplify; over 10^3 steps 1e-12 is ample and
# still 10^6 times below any modelling error these tests look for.
ROUND_OFF = 1e-12


def run(block, u, state=None):
    s = block.initial_state() if state is None else state
    ys = []
    for uk in u:
        s, y = block.step(s, float(uk))
        ys.append(y)
    return np.array(ys)


def test_zoh_first_order_step_is_exact_at_the_samples():
    tau = 0.1
    tf = DiscreteTF(num=(1.0,), den=(tau, 1.0), dt=DT, method="zoh")
    y = run(tf, np.ones(500))
    k = np.arange(500)
    # ZOH is exact for a held input; y[k] is the response at t = k·dt to a step at t = 0.
    assert np.max(np.abs(y - (1.0 - np.exp(-k * DT / tau)))) < ROUND_OFF


def test_zoh_second_order_step_matches_the_continuous_step_at_the_samples():
    num, den = (25.0,), (1.0, 2 * 0.3 * 5.0, 25.0)
    tf = DiscreteTF(num=num, den=den, dt=DT, method="zoh")
    t = np.arange(1000) * DT
    _, yc = signal.step((num, den), T=t)
    # exact for a held step; scipy's step() integrates by matrix exponential too (1e-10)
    assert np.max(np.abs(run(tf, np.ones(1000)) - yc)) < 1e-9


def test_tustin_is_the_continuous_response_at_the_warped_frequency():
    num, den = (2.0, 30.0), (0.01, 0.3, 1.0)
    tf = DiscreteTF(num=num, den=den, dt=DT, method="bilinear")
    w = np.logspace(-1, np.log10(0.9 * math.pi / DT), 40)
    warped = 2.0 / DT * np.tan(w * DT / 2.0)
    # The bilinear map is an identity between H_d(e^{jω dt}) and H_c(j·warped): only
    # round-off separates them.
    assert np.allclose(tf.frequency_response(w), tf.continuous_response(warped), rtol=1e-9)


def test_prewarped_tustin_is_exact_at_the_prewarp_frequency():
    wc = 150.0
    lp = first_order_lowpass(wc, DT, "bilinear", prewarp_rad_s=wc)
    assert abs(abs(lp.frequency_response(wc)[0]) - 1 / math.sqrt(2)) < 1e-12
    plain = first_order_lowpass(wc, DT, "bilinear")
    # without prewarp the -3 dB point is elsewhere (a test that this test can fail)
    assert abs(abs(plain.frequency_response(wc)[0]) - 1 / math.sqrt(2)) > 1e-3


@pytest.mark.parametrize("poles", [(-20.0,), (-20.0, -60.0), (-20.0, -60.0, -120.0),
                                   (-20.0, -60.0, -120.0, -200.0)])
@pytest.mark.parametrize("method", ["zoh", "bilinear"])
def test_stepping_matches_scipy_lfilter(poles, method):
    """The unrolled (order 1, 2) and generic DF2T loops against an independent filter.

    Well separated poles (z = 0.67 … 0.96): the recursions amplify round-off by at most
    ~1/(1 − |z|) ≈ 25, so ROUND_OFF still holds relative to the output's size.
    """
    den = tuple(np.poly(poles))
    num = tuple(np.linspace(0.5, 1.5, len(den)) * den[-1])     # proper, with feed-through
    tf = DiscreteTF(num=num, den=den, dt=DT, method=method)
    u = np.random.default_rng(1).normal(size=300)
    ref = signal.lfilter(tf.num_z, tf.den_z, u)
    assert np.max(np.abs(run(tf, u) - ref)) < ROUND_OFF * max(1.0, np.max(np.abs(ref)))


def test_zero_order_gain():
    tf = DiscreteTF(num=(3.0,), den=(1.0,), dt=DT, method="zoh")
    assert tf.order == 0 and tf.step((), 2.0) == ((), 6.0)


def test_zero_transfer_function_is_allowed():
    tf = DiscreteTF(num=(0.0,), den=(1.0, 1.0), dt=DT, method="bilinear")
    assert np.all(run(tf, np.ones(10)) == 0.0)


def test_initial_state_holds_the_steady_state():
    tf = DiscreteTF(num=(1.0, 3.0), den=(0.02, 0.3, 1.0), dt=DT, method="bilinear")
    u0 = 2.5
    y = run(tf, np.full(200, u0), state=tf.initial_state(u0))
    assert tf.dc_gain == pytest.approx(3.0, rel=1e-12)   # DC gain of both methods is exact
    assert np.max(np.abs(y - 3.0 * u0)) < ROUND_OFF * 10
    assert tf.steady_state_initial(u0) == tf.initial_state(u0)


def test_integrator_has_no_steady_state():
    integ = DiscreteTF(num=(1.0,), den=(1.0, 0.0), dt=DT, method="bilinear")
    assert math.isinf(integ.dc_gain)
    assert integ.initial_state() == (0.0,)
    with pytest.raises(ParameterError) as e:
        integ.initial_state(1.0)
    assert e.value.name == "u0"
    # a ramp: Tustin integrates a constant exactly (trapezoids)
    y = run(integ, np.ones(5))
    assert np.allclose(y, DT * (np.arange(5) + 0.5), atol=ROUND_OFF)


def test_lead_lag_gains():
    ll = lead_lag(2.0, 40.0, DT, "bilinear", gain=1.5)
    assert ll.dc_gain == pytest.approx(1.5, rel=1e-12)
    # Tustin maps s = ∞ to z = −1 (Nyquist): the high-frequency gain gain·ω_p/ω_z exactly
    assert abs(ll.frequency_response(math.pi / DT)[0]) == pytest.approx(1.5 * 20.0, rel=1e-9)


# ------------------------------------------------------------------- validation
@pytest.mark.parametrize("dt", [0.0, -0.001, math.nan, math.inf, "0.002"])
def test_bad_dt_is_refused(dt):
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0,), den=(1.0, 1.0), dt=dt, method="zoh")
    assert e.value.name == "dt"


def test_dt_bound_on_the_fastest_root():
    # pole at 250 rad/s: |p|·dt = 0.5 exactly at dt = 2 ms is accepted, just above is not
    DiscreteTF(num=(1.0,), den=(1 / 250.0, 1.0), dt=0.002, method="zoh")
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0,), den=(1 / 250.0, 1.0), dt=0.00201, method="zoh")
    assert e.value.name == "dt" and "250" in str(e.value)
    # zeros count as well: a fast lead zero is mis-represented just like a fast pole
    with pytest.raises(ParameterError):
        DiscreteTF(num=(1 / 1000.0, 1.0), den=(1.0, 1.0), dt=DT, method="bilinear")
    # the caller may widen the bound up to Nyquist, not beyond
    DiscreteTF(num=(1.0,), den=(1 / 1000.0, 1.0), dt=DT, method="bilinear", max_root_dt=2.0)
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0,), den=(1.0, 1.0), dt=DT, method="zoh", max_root_dt=3.2)
    assert e.value.name == "max_root_dt"
    assert DEFAULT_MAX_ROOT_DT == 0.5
    with pytest.raises(ParameterError) as e:
        check_root_bound([0.0, -300.0], DT)
    assert e.value.name == "dt"


def test_improper_unstable_and_unknown_method_are_refused():
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0, 0.0, 0.0), den=(1.0, 1.0), dt=DT, method="zoh")
    assert e.value.name == "num" and "proper" in str(e.value)
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0,), den=(1.0, -1.0), dt=DT, method="zoh")
    assert e.value.name == "den"
    DiscreteTF(num=(1.0,), den=(1.0, -1.0), dt=DT, method="zoh", allow_unstable=True)
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0,), den=(1.0, 1.0), dt=DT, method="euler")  # type: ignore[arg-type]
    assert e.value.name == "method"
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(1.0,), den=(0.0, 0.0), dt=DT, method="zoh")
    assert e.value.name == "den"
    with pytest.raises(ParameterError) as e:
        DiscreteTF(num=(math.nan,), den=(1.0, 1.0), dt=DT, method="zoh")
    assert e.value.name == "num"


def test_prewarp_is_refused_beyond_nyquist_and_for_zoh():
    with pytest.raises(ParameterError) as e:
        first_order_lowpass(10.0, DT, "bilinear", prewarp_rad_s=math.pi / DT)
    assert e.value.name == "prewarp_rad_s"
    with pytest.raises(ParameterError) as e:
        first_order_lowpass(10.0, DT, "zoh", prewarp_rad_s=10.0)
    assert e.value.name == "prewarp_rad_s"


def test_design_objects_are_immutable():
    tf = first_order_lowpass(10.0, DT, "zoh")
    with pytest.raises(dataclasses.FrozenInstanceError):
        tf.dt = 0.001  # type: ignore[misc]


# ------------------------------------------------------------------- state space
def test_siso_state_space_equals_the_transfer_function():
    num, den = (1.0, 3.0), (0.02, 0.3, 1.0)
    A, B, C, D = signal.tf2ss(num, den)
    for method in ("zoh", "bilinear"):
        tf = DiscreteTF(num=num, den=den, dt=DT, method=method)
        ss = DiscreteSS(A=A, B=B, C=C, D=D, dt=DT, method=method)
        u = np.random.default_rng(2).normal(size=200)
        assert np.max(np.abs(run(ss, u) - run(tf, u))) < ROUND_OFF
        w = np.logspace(-1, 2.5, 20)
        assert np.allclose(ss.frequency_response(w), tf.frequency_response(w), rtol=1e-9)
        x0 = ss.initial_state(1.7)
        assert ss.step(x0, 1.7)[0] == pytest.approx(x0, abs=ROUND_OFF)


def test_mimo_state_space_steps_tuples():
    # a mass with damping: states (velocity, position), input torque, both states out
    ss = DiscreteSS(A=((-0.1, 0.0), (1.0, 0.0)), B=((0.25,), (0.0,)), C=((1.0, 0.0), (0.0, 1.0)),
                    D=((0.0,), (0.0,)), dt=DT, method="zoh")
    x, y = ss.step((0.0, 0.0), 4.0)
    assert isinstance(y, tuple) and len(y) == 2 and y == (0.0, 0.0)
    # velocity after one held step: (1 − e^{−0.1 dt})·4·0.25/0.1
    assert x[0] == pytest.approx((1 - math.exp(-0.1 * DT)) * 10.0, rel=1e-12)
    assert ss.frequency_response([1.0]).shape == (1, 2, 1)
    with pytest.raises(ParameterError) as e:
        DiscreteSS(A=((0.0, 1.0),), B=((1.0,),), C=((1.0,),), D=((0.0,),), dt=DT, method="zoh")
    assert e.value.name == "A"
    with pytest.raises(ParameterError) as e:
        DiscreteSS(A=((-1.0,),), B=((1.0,),), C=((1.0,),), D=((0.0,),), dt=1.0, method="zoh")
    assert e.value.name == "dt"
