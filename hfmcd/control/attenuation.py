"""Forward disturbance attenuation: velocity-type impedance on a nominal model, (4.1), fig. 4.5.

The forward axis is the mean wheel angle θ with the torque τ_θ = τ_l + τ_r (docs/
architecture.md). A nominal model driven by the known forward torque (rider plus feedforward
assist, both wheels summed) gives the velocity the chair would have on level ground; the
deviation of the measured θ̇ from it is fed back through C = J_d s + B_d:

    ω_n  = τ_known / (J_n s + B_n)
    τ_fb = (J_d s/(s/ω_f + 1) + B_d)(ω_n − θ̇)

so that a disturbance (gravity on a slope) sees the chair heavier and more damped,

    1/(J s + B)  →  1/((J + J_d) s + (B + B_d))                       # (4.1)

This is the velocity-control case (K_d = 0) of the generalised impedance (2.13); there is no
stiffness, so on a hill the chair is not held (fig. 4.4 is avoided): with no rider torque it
rolls back at the steady velocity d_θ/(B + B_d), d_θ < 0 the gravity torque of an uphill
(DESIGN.md section 1), and the controller supplies −B_d·θ̇ of the B + B_d that hold it.

The pure derivative is realised through a first-order filter (cut-off ω_f), which does not
change the steady state. The feedback torque is split equally between the wheels:
τ_l = τ_r = τ_fb/2 (τ_lat = 0, see :func:`hfmcd.control.impedance.split_to_wheels`).

Discretisation: nominal model ZOH, C(s) Tustin by default (see
:class:`~hfmcd.control.impedance.ImpedanceController`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.control.discrete import DEFAULT_MAX_ROOT_DT, Method
from hfmcd.control.impedance import (
    ImpedanceConfig,
    ImpedanceController,
    ImpedanceState,
    split_to_wheels,
)
from hfmcd.types import ChairModel

_CHAIR = ChairModel()


@dataclass(frozen=True, slots=True)
class ForwardAttenuationConfig:
    """Parameters of the forward attenuation controller (fig. 4.5), SI units, τ_θ axis.

    Fields (defaults for the 100 kg chair of :class:`~hfmcd.types.ChairModel`)
    ------
    J_n, B_n
        Nominal forward model referred to θ, kg·m² and N·m·s/rad. Default
        ChairModel.J_theta = 9.2, ChairModel.B_theta = 1.0.
    J_d
        Added inertia, kg·m² (≥ 0). Default 0: (J + J_d)/(B + B_d) ≈ 0.44 s is already a calm
        response to a change of slope; J_d > 0 slows it (fig. 4.9, "J_d adjusts the response
        time").
    B_d
        Added damping, N·m·s/rad (≥ 0). Default 20: with no rider torque, a 5 % uphill
        (d_θ ≈ −14.7 N·m) rolls the chair back at 14.7/21 = 0.70 rad/s ≈ 0.21 m/s instead
        of accelerating to 4 m/s, and the controller holds 14 of the 14.7 N·m.
    derivative_cutoff_rad_s
        ω_f of the J_d term, rad/s. Default 30.
    max_error_rad_s
        Leash on ω_n − θ̇, rad/s. Default 3.0 (0.9 m/s): caps the B_d term at 60 N·m, which
        still brakes a 12° downhill, while a chair pushed against an obstacle cannot wind
        the nominal model up.
    method
        Discretisation of C(s); default "bilinear".
    """

    J_n: float = _CHAIR.J_theta
    B_n: float = _CHAIR.B_theta
    J_d: float = 0.0
    B_d: float = 20.0
    derivative_cutoff_rad_s: float = 30.0
    max_error_rad_s: float = 3.0
    method: Method = "bilinear"
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def impedance(self) -> ImpedanceConfig:
        """The same design as a generalised impedance (K_d = 0); validates every field."""
        return ImpedanceConfig(J_n=self.J_n, B_n=self.B_n, J_d=self.J_d, B_d=self.B_d,
                               K_d=0.0, derivative_cutoff_rad_s=self.derivative_cutoff_rad_s,
                               max_error_rad_s=self.max_error_rad_s, method=self.method,
                               max_root_dt=self.max_root_dt)

    def __post_init__(self) -> None:
        self.impedance()

    @classmethod
    def from_chair(cls, chair: ChairModel, **overrides: object) -> ForwardAttenuationConfig:
        """Nominal model from a ChairModel (J_theta, B_theta); other fields as given."""
        return cls(J_n=chair.J_theta, B_n=chair.B_theta, **overrides)  # type: ignore[arg-type]


class ForwardAttenuationOutput(NamedTuple):
    """Feedback torque on the forward axis, its split and the signals behind it."""

    torque_nm: float                 # τ_fb on the θ axis (sum of both wheels), N·m
    torque_l_nm: float               # τ_fb/2
    torque_r_nm: float               # τ_fb/2
    nominal_velocity_rad_s: float    # ω_n
    error_rad_s: float               # ω_n − θ̇


class ForwardAttenuation:
    """Forward velocity-type disturbance attenuation (fig. 4.5).

    ``ForwardAttenuation(config, dt)``;
    ``step(state, known_torque_nm, velocity_rad_s) -> (state, ForwardAttenuationOutput)``
    with ``known_torque_nm`` the forward torque the controller knows acts on the chair
    this tick (rider τ_h,l + τ_h,r plus the feedforward assist of both wheels; N·m) and
    ``velocity_rad_s`` the mean wheel rate θ̇ (observer estimate), rad/s.
    """

    __slots__ = ("config", "dt", "_impedance")

    def __init__(self, config: ForwardAttenuationConfig, dt: float) -> None:
        self.config = config
        self._impedance = ImpedanceController(config.impedance(), dt)
        self.dt = self._impedance.dt

    def initial_state(self, velocity_rad_s: float = 0.0) -> ImpedanceState:
        """Nominal model at the current velocity: no torque at switch-on."""
        return self._impedance.initial_state(velocity_rad_s)

    def step(self, state: ImpedanceState, known_torque_nm: float, velocity_rad_s: float
             ) -> tuple[ImpedanceState, ForwardAttenuationOutput]:
        """One tick (plain floats)."""
        state, out = self._impedance.step(state, known_torque_nm, velocity_rad_s)
        left, right = split_to_wheels(out.torque_nm, 0.0)
        return state, ForwardAttenuationOutput(out.torque_nm, left, right,
                                               out.nominal_velocity_rad_s, out.error_rad_s)
