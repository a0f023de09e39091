"""Bad parameters are refused when the core is built, with an error naming the parameter
and its allowed range (issue 3).

Through the paths the daemon uses: ``core_config(default_params().with_changes(...))``
(the schema, then the block configs it builds) and ``Core(config)`` (the discretisations);
the block tests check the blocks alone. Each case asserts the ParameterError's ``name`` and
that its ``allowed`` text states a range or bound with numbers, so a refusal that says
only "invalid" fails.
"""

from __future__ import annotations

import re

import pytest

from hfmcd.control import ForwardAttenuationConfig, LateralForceConfig, SensorlessAssistConfig
from hfmcd.core import Core, CoreConfig, build_core
from hfmcd.errors import ParameterError
from hfmcd.params.mapping import core_config, default_params
from hfmcd.types import ChairModel

P = default_params()
NUMBER = re.compile(r"\d")


def refused(build) -> ParameterError:
    with pytest.raises(ParameterError) as info:
        build()
    err = info.value
    assert NUMBER.search(err.allowed), f"no range in {err}"
    return err


def with_changes(changes: dict) -> Core:
    """The daemon's path: schema → CoreConfig → Core (blocks discretised)."""
    return Core(core_config(P.with_changes(changes)))


def test_the_defaults_build() -> None:
    core = build_core(core_config(P))
    assert core.config.dt == 0.002


# -- negative inertia ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["chair.J_theta", "chair.J_phi", "chair.J_yaw",
                                  "sensorless.J_n", "sensorless.J_M", "attenuation.J_d"])
def test_negative_inertia_is_refused_by_the_schema(name: str) -> None:
    err = refused(lambda: with_changes({name: -1.0}))
    assert err.name == name and err.value == -1.0


def test_negative_inertia_is_refused_by_the_core_config() -> None:
    """Not only the schema: a CoreConfig built in code is checked by the blocks."""
    assert refused(lambda: Core(CoreConfig(chair=ChairModel(J_theta=-9.2)))).name == "J_theta"
    assert refused(lambda: Core(CoreConfig(
        sensorless=SensorlessAssistConfig(J_n=-4.6)))).name == "J_n"


# -- an unstable nominal model ------------------------------------------------------------

@pytest.mark.parametrize("name", ["chair.B_theta", "sensorless.B_n"])
def test_negative_nominal_damping_is_refused_by_the_schema(name: str) -> None:
    """1/(J_n s + B_n) with B_n < 0 has a pole in the right half plane."""
    assert refused(lambda: with_changes({name: -0.1})).name == name


@pytest.mark.parametrize("block", [
    lambda: CoreConfig(attenuation=ForwardAttenuationConfig(J_n=9.2, B_n=-1.0)),
    lambda: CoreConfig(lateral_force=LateralForceConfig(J_n=4.29, B_n=-1.0)),
])
def test_an_unstable_nominal_model_is_refused_by_the_blocks(block) -> None:
    err = refused(lambda: Core(block()))
    assert err.name == "B_n" and "unstable" in err.allowed


# -- a sample period the discretisation cannot serve ----------------------------------------

@pytest.mark.parametrize("rate_hz, cutoff", [(50.0, 50.0), (90.0, 50.0), (300.0, 200.0)])
def test_a_sample_period_too_long_for_the_observer_is_refused(rate_hz: float, cutoff: float
                                                              ) -> None:
    """The reaction torque observer's pole ω_c needs ω_c·dt <= 0.5 (docs/estimation.md):
    at 50 Hz that is 25 rad/s, below the default 50 rad/s. The error names the cut-off,
    the bound at this dt and the dt."""
    cfg = core_config(P.with_changes({"loop.rate_hz": rate_hz,
                                      "observer.dob_cutoff_rad_s": cutoff}))
    err = refused(lambda: Core(cfg))
    assert err.name == "cutoff_rad_s" and err.value == cutoff
    assert f"{0.5 * rate_hz:g} rad/s" in err.allowed and f"dt = {1.0 / rate_hz}" in err.allowed


def test_the_bound_itself_is_served() -> None:
    """ω_c·dt = 0.5 exactly is allowed (250 rad/s at 500 Hz), so the refusal above is the
    bound and not a stricter rule."""
    Core(core_config(P.with_changes({"observer.dob_cutoff_rad_s": 250.0})))


def test_a_loop_rate_below_the_safety_period_is_refused() -> None:
    """The safety monitor's period is at most 0.02 s, so the schema itself refuses a loop
    rate below 50 Hz, naming the parameter the user wrote (not the block's dt_s)."""
    err = refused(lambda: with_changes({"loop.rate_hz": 20.0}))
    assert err.name == "loop.rate_hz" and "50" in err.allowed


def test_a_core_dt_outside_its_range_is_refused() -> None:
    assert refused(lambda: Core(CoreConfig(dt=0.06))).name == "dt"


# -- B_n, J_n against the stability bound (5.15) ---------------------------------------------

def test_nominal_inertia_beyond_the_stability_bound_is_refused() -> None:
    """(5.15): J_n < J + (J B_M + (B + A) J_M)/A = 4.6 + (4.6·0.16 + 10.5·1.5)/10 = 6.2486
    kg·m² for the lightest real wheel. 7.0 is inside the schema's range, outside the bound."""
    err = refused(lambda: with_changes({"sensorless.J_n": 7.0}))
    assert err.name == "J_n" and "6.2486" in err.allowed and "(5.15)" in err.allowed
    with_changes({"sensorless.J_n": 6.2})                       # just inside: built


def test_nominal_damping_beyond_the_stability_bound_is_refused() -> None:
    """(5.15): B_n < B + (B + A) B_M/A = 0.5 + 10.5·0.16/10 = 0.668 N·m·s/rad."""
    err = refused(lambda: with_changes({"sensorless.B_n": 0.7}))
    assert err.name == "B_n" and "0.668" in err.allowed and "(5.15)" in err.allowed
    with_changes({"sensorless.B_n": 0.66})


def test_the_bound_moves_with_the_design() -> None:
    """A larger A tightens the J_n bound towards J: with A = 100 it is
    4.6 + (4.6·0.16 + 100.5·1.5)/100 = 6.11486, so 6.2 is refused there."""
    err = refused(lambda: with_changes({"sensorless.A": 100.0, "sensorless.J_n": 6.2}))
    assert err.name == "J_n" and "6.11486" in err.allowed
