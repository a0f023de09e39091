"""Wheelchair plant: two driven wheels and the body as an inverted pendulum on a cart (L1, pure).

The model is the nonlinear cart-pendulum of the dissertation's (3.2), (3.3), written on a slope,
with the unilateral contact of the casters (front) and the anti-tip wheels (back), yaw from the
wheel difference with casters that carry no cornering force (§4.3.1), Coulomb and viscous
rolling losses, and the drive (motor current-loop lag, torque limit, winding heat, battery).

Coordinates (DESIGN.md section 1): θ_l, θ_r the absolute wheel angles (forward positive; with
rolling and no slip the path distance is s = r θ, θ = (θ_l + θ_r)/2); φ the pitch of the frame
from the absolute vertical, nose-up positive (0 on level ground with all four wheels down, equal
to the slope α on a uniform uphill); φ_c = φ − φ0 + lean the angle of the body's centre of
gravity from the vertical through the axle, positive behind the axle (4.5); ψ the heading,
positive to the left, ψ = ψ_0 + r (θ_r − θ_l)/W.

Equations of motion (Lagrange, cart on a slope α, pendulum angle from the absolute vertical):

    J_θ θ̈ − m l r cos(φ_c − α) φ̈ + m l r sin(φ_c − α) φ̇² = Q_θ                  (3.2)
    J_φ φ̈ − m l r cos(φ_c − α) θ̈ − m g l cos β sin φ_c + B_φ φ̇ = Q_φ + λ        (3.3)
    J_yaw (θ̈_r − θ̈_l) + B_yaw (θ̇_r − θ̇_l) = Δτ + d_lat

    J_θ = (M + m) r² + 2 I_w        (referred to θ with τ_θ = τ_l + τ_r)
    J_φ = J_m + m l²                (body pitch about the axle)
    J_yaw = 2 I_z r² / W² + I_w     (referred to θ_r − θ_l with Δτ = τ_r − τ_l)

    Q_θ = τ_θ − (M + m) g r sin α + τ_roll − B_θ θ̇ + F_h r
    Q_φ = τ_θ + F_h (b_h sin(φ − α) − h_h cos(φ − α))

(3.2) in the text prints (M+m) r where the kinetic energy ½ (M+m) (r θ̇)² gives (M+m) r²: the
printed form is not dimensionally consistent and this module uses r². With α = 0 the equations
are the text's (3.2), (3.3) exactly.

τ_θ, the sum of motor and rider rim torques, acts between wheel and frame, so its reaction
pitches the body nose-up (the +τ_θ in Q_φ): a torque between two bodies does work on their
relative angle θ + φ. F_h is a helper's push at the handles, parallel to the path, at b_h behind
and h_h above the axle. λ ≥ 0 is the casters' contact torque about the axle (their normal load
times their distance ahead); the anti-tip wheels give λ ≤ 0 when the frame has pitched the
anti-tip angle above the ground chord it rests on.

Contact: while λ ≥ 0 the frame rests on the casters (φ follows the chord from the wheels' to the
casters' ground contact); when λ would turn negative the casters lift (a wheelie) and the
pendulum moves freely; when it comes back down it lands inelastically (the impulse moves θ̇ by
the coupling of the mass matrix). Rolling losses: each rear wheel c_w N_i r tanh(θ̇_i / ε), the
casters a drag c_c N_c along the velocity of their contact point (they swivel, so they resist
rolling but produce no cornering force); viscous B_θ, B_yaw. Cross slope β (right side lower
positive) puts the lateral gravity component on the centre of gravity, which is ahead of the
axle, so it turns the chair downhill; the load it shifts onto the downhill wheel adds to that.

Integration: semi-implicit (symplectic) Euler, v ← v + h a then q ← q + h v, with the contact
treated as a constraint on the pitch (velocity-level projection, the scheme of rigid-body
engines). The fastest mode is the wheelie pitch mode, ω = √(m g l/(J_φ − (m l r)²/J_θ)) ≈ 6.6
rad/s free and up to ≈ 10 rad/s under the rider's balance reflex; the rolling sign is
regularised over ε = 0.02 m/s, a time constant of ≥ 0.1 s; with h = 1 ms both give ω h ≤ 0.01.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import NamedTuple

from hfmcd.errors import ParameterError
from hfmcd.types import GRAVITY_M_S2, ChairModel, require_positive, require_range

_G = GRAVITY_M_S2


class PitchContact(IntEnum):
    """What holds the body in pitch."""

    CASTERS = 0    # all four wheels down: the casters carry load (λ ≥ 0)
    WHEELIE = 1    # casters lifted, body free on the rear wheels
    ANTI_TIP = 2   # tipped back onto the anti-tip wheels (λ ≤ 0)


@dataclass(frozen=True, slots=True)
class DriveParameters:
    """Hub motors (current-controlled) and battery of a 24 V power-assist chair.

    Defaults are typical of a 24 V direct-drive hub motor pair on a 6 Ah pack (assumptions, not
    measured on a JW-II): torque limit and current-loop lag of the motor node, torque constant
    and winding resistance for heat and current, a first-order thermal model, and a battery with
    open-circuit voltage linear in the state of charge and a series resistance.
    """

    torque_max_nm: float = 40.0           # per motor, at the wheel (current limit)
    time_constant_s: float = 0.004        # current loop, first order
    torque_constant_nm_a: float = 1.2     # k_t at the wheel
    winding_resistance_ohm: float = 0.25
    thermal_capacity_j_k: float = 900.0
    thermal_resistance_k_w: float = 1.2   # winding to ambient (time constant ≈ 18 min)
    ambient_c: float = 25.0
    battery_capacity_ah: float = 6.0
    battery_full_v: float = 25.5          # open-circuit voltage at full charge
    battery_empty_v: float = 21.0         # open-circuit voltage at empty (the BMS cuts off there)
    battery_resistance_ohm: float = 0.12
    quiescent_current_a: float = 0.4      # electronics

    def __post_init__(self) -> None:
        for name in ("torque_max_nm", "torque_constant_nm_a", "thermal_capacity_j_k",
                     "thermal_resistance_k_w", "battery_capacity_ah", "battery_full_v",
                     "battery_empty_v"):
            require_positive(name, getattr(self, name))
        for name in ("time_constant_s", "winding_resistance_ohm", "battery_resistance_ohm",
                     "quiescent_current_a"):
            require_range(name, getattr(self, name), 0.0, math.inf)
        require_range("ambient_c", self.ambient_c, -40.0, 60.0, "°C")
        if self.battery_empty_v >= self.battery_full_v:
            raise ParameterError("battery_empty_v", self.battery_empty_v,
                                 f"must be below battery_full_v = {self.battery_full_v}")


class _Derived(NamedTuple):
    """Constants of the equations, computed once from the physical parameters."""

    r: float
    track: float
    m_total: float      # M + m
    m_body: float       # m: frame + rider (everything that pitches)
    l: float            # body CoG distance from the axle
    phi0: float         # CoG angle ahead of the vertical through the axle, frame level (4.5)
    J_theta: float
    J_phi: float
    J_yaw: float
    mgl: float
    mlr: float
    h_cg: float         # height of the whole chair's CoG above the ground, frame level


@dataclass(frozen=True, slots=True)
class PlantParameters:
    """Physical parameters of chair plus rider (SI). Defaults: 100 kg in all, JW-II class.

    The defaults reproduce `hfmcd.types.ChairModel`'s nominal values (see
    :meth:`nominal_chair_model`): J_θ = 100·0.3² + 2·0.1 = 9.2 kg·m², J_φ ≈ 25.4 kg·m²,
    φ0 ≈ 0.20 rad, J_yaw ≈ 4.29 kg·m², B_θ = B_yaw = 1.0, B_φ = 5.0. Masses and CoG positions
    are assumptions for a seated adult in a folding chair with hub motors (the dissertation
    gives none); the body CoG 9.2 cm ahead of and 0.455 m above the axle (φ0 = 0.20 rad, a
    static rear stability of 11.5°) lifts the casters at about 34 N·m total wheel torque from
    rest on level ground (leaning forward raises that; the rider patterns lean into their
    strokes): a hard push, or an ordinary one with assist, pops them.

    Body positions are in frame coordinates with the frame level: "ahead" along the frame's
    forward axis, "above" from the axle.
    """

    wheel_radius_m: float = 0.30
    track_m: float = 0.56
    wheel_mass_kg: float = 6.0                 # each rear wheel with its hub motor
    wheel_inertia_kg_m2: float = 0.10          # each, about the axle
    frame_mass_kg: float = 18.0                # frame, seat, battery, casters
    frame_cog_ahead_m: float = 0.10
    frame_cog_above_axle_m: float = 0.20
    frame_pitch_inertia_kg_m2: float = 0.8     # about its own CoG
    frame_yaw_inertia_kg_m2: float = 1.1       # about the vertical through the axle midpoint
    rider_mass_kg: float = 70.0
    rider_cog_ahead_m: float = 0.090
    rider_cog_above_axle_m: float = 0.52
    rider_pitch_gyration_m: float = 0.245      # radius of gyration about own CoG, pitch
    rider_yaw_gyration_m: float = 0.256        # radius of gyration about own CoG, yaw
    caster_ahead_m: float = 0.45               # caster ground contact ahead of the axle
    antitip_pitch_rad: float = 0.35            # frame pitch over the ground at the anti-tip stop
    handle_behind_m: float = 0.25              # push handles, behind the axle
    handle_above_axle_m: float = 0.65
    viscous_theta_nm_s_rad: float = 1.0        # B_θ, referred to θ
    viscous_yaw_nm_s_rad: float = 1.0          # B_yaw, referred to θ_r − θ_l
    pitch_damping_nm_s_rad: float = 5.0        # B_φ (B_m of (3.3))
    rolling_coeff_wheel: float = 0.008         # pneumatic rear tyre on a hard floor
    rolling_coeff_caster: float = 0.03         # small solid caster
    rolling_speed_epsilon_m_s: float = 0.02    # sign regularisation of Coulomb rolling loss
    pushrim_radius_m: float = 0.27
    hand_speed_max_m_s: float = 4.0            # rim speed at which a forward push fades out
    helper_speed_max_m_s: float = 2.0          # walking speed at which a helper's push fades out
    drive: DriveParameters = DriveParameters()
    _k: _Derived = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "track_m", "wheel_mass_kg", "wheel_inertia_kg_m2",
                     "frame_mass_kg", "frame_cog_above_axle_m", "rider_cog_above_axle_m",
                     "caster_ahead_m", "pushrim_radius_m", "hand_speed_max_m_s",
                     "helper_speed_max_m_s", "rolling_speed_epsilon_m_s"):
            require_positive(name, getattr(self, name))
        for name in ("frame_pitch_inertia_kg_m2", "frame_yaw_inertia_kg_m2",
                     "rider_pitch_gyration_m", "rider_yaw_gyration_m", "handle_behind_m",
                     "viscous_theta_nm_s_rad", "viscous_yaw_nm_s_rad", "pitch_damping_nm_s_rad",
                     "rolling_coeff_wheel", "rolling_coeff_caster"):
            require_range(name, getattr(self, name), 0.0, math.inf)
        require_range("rider_mass_kg", self.rider_mass_kg, 1e-3, 250.0, "kg")
        for name in ("frame_cog_ahead_m", "rider_cog_ahead_m", "handle_above_axle_m"):
            require_range(name, getattr(self, name), -2.0, 2.0, "m")
        require_range("antitip_pitch_rad", self.antitip_pitch_rad, 0.05, math.pi / 2, "rad")
        if not isinstance(self.drive, DriveParameters):
            raise ParameterError("drive", self.drive, "must be a DriveParameters")
        object.__setattr__(self, "_k", self._derive())

    def _derive(self) -> _Derived:
        r, w = self.wheel_radius_m, self.track_m
        mf, mr = self.frame_mass_kg, self.rider_mass_kg
        m = mf + mr
        m_total = m + 2.0 * self.wheel_mass_kg
        x = (mf * self.frame_cog_ahead_m + mr * self.rider_cog_ahead_m) / m
        z = (mf * self.frame_cog_above_axle_m + mr * self.rider_cog_above_axle_m) / m
        l = math.hypot(x, z)
        j_phi = (self.frame_pitch_inertia_kg_m2
                 + mf * (self.frame_cog_ahead_m ** 2 + self.frame_cog_above_axle_m ** 2)
                 + mr * (self.rider_pitch_gyration_m ** 2 + self.rider_cog_ahead_m ** 2
                         + self.rider_cog_above_axle_m ** 2))
        i_w = self.wheel_inertia_kg_m2
        # yaw about the vertical through the axle midpoint: body, rider, wheels (at ±W/2,
        # diametral inertia about I_w/2 for a thin wheel)
        i_z = (self.frame_yaw_inertia_kg_m2
               + mr * (self.rider_yaw_gyration_m ** 2 + self.rider_cog_ahead_m ** 2)
               + 2.0 * (self.wheel_mass_kg * (w / 2.0) ** 2 + i_w / 2.0))
        h_cg = (2.0 * self.wheel_mass_kg * r + m * (r + z)) / m_total
        return _Derived(
            r=r, track=w, m_total=m_total, m_body=m, l=l, phi0=math.atan2(x, z),
            J_theta=m_total * r * r + 2.0 * i_w, J_phi=j_phi,
            J_yaw=2.0 * i_z * r * r / (w * w) + i_w,
            mgl=m * _G * l, mlr=m * l * r, h_cg=h_cg)

    # derived quantities, for tests and for the linear models
    @property
    def total_mass_kg(self) -> float:
        """M + m: wheels, frame and rider."""
        return self._k.m_total

    @property
    def body_mass_kg(self) -> float:
        """m: the pitching body (frame and rider)."""
        return self._k.m_body

    @property
    def cog_distance_m(self) -> float:
        """l: distance of the body's centre of gravity from the axle."""
        return self._k.l

    @property
    def phi0_rad(self) -> float:
        """φ0 of (4.5): the body CoG's angle ahead of the vertical through the axle, frame level."""
        return self._k.phi0

    @property
    def J_theta(self) -> float:
        """(M + m) r² + 2 I_w, kg·m², referred to θ = (θ_l + θ_r)/2 with τ_θ = τ_l + τ_r."""
        return self._k.J_theta

    @property
    def J_phi(self) -> float:
        """J_m + m l², kg·m²: body pitch inertia about the axle."""
        return self._k.J_phi

    @property
    def J_yaw(self) -> float:
        """2 I_z r²/W² + I_w, kg·m², referred to θ_r − θ_l with Δτ = τ_r − τ_l."""
        return self._k.J_yaw

    def for_rider(self, mass_kg: float) -> PlantParameters:
        """The same chair with a rider of another mass (same posture; inertia ∝ mass).

        For example 40, 75 and 120 kg give J_θ = 6.5, 9.65 and 13.7 kg·m².
        """
        require_range("rider_mass_kg", mass_kg, 1e-3, 250.0, "kg")
        return replace(self, rider_mass_kg=float(mass_kg))

    def nominal_chair_model(self, encoder_counts_per_rev: int = 4096) -> ChairModel:
        """The linear models these parameters give: (3.7), (3.8) and the yaw model.

        On the casters the pitch is held, so the forward dynamics are exactly
        J_θ θ̈ + B_θ θ̇ = τ_θ + d_θ (3.7); J_φ, B_φ are the body's pitch inertia and damping
        about the axle (3.8) and φ0 its CoG angle (4.5).
        """
        k = self._k
        return ChairModel(
            wheel_radius_m=k.r, track_m=k.track, J_theta=k.J_theta,
            B_theta=self.viscous_theta_nm_s_rad, J_yaw=k.J_yaw,
            B_yaw=self.viscous_yaw_nm_s_rad, J_phi=k.J_phi, B_phi=self.pitch_damping_nm_s_rad,
            phi0_rad=k.phi0, encoder_counts_per_rev=encoder_counts_per_rev)


class GroundSlope(NamedTuple):
    """The ground under the chair, in the road's frame.

    along_rad: slope of the road where the rear wheels touch it, uphill positive.
    cross_rad: cross slope, positive when the right side is lower.
    heading_rad: the road's direction in the world frame (left positive); the plant rotates
        the slope into the chair's heading, so a chair that turns on a cross slope meets an
        along-path slope.
    caster_pitch_rad: pitch of the chord from the rear wheels' to the casters' contact
        (what the frame rests on); None means the uniform slope, equal to along_rad.
    """

    along_rad: float = 0.0
    cross_rad: float = 0.0
    heading_rad: float = 0.0
    caster_pitch_rad: float | None = None


LEVEL = GroundSlope()


class PlantState(NamedTuple):
    """True state of the plant (SI; angles in rad, rates in rad/s)."""

    x_m: float = 0.0                     # position on the ground, world frame
    y_m: float = 0.0
    heading_rad: float = 0.0             # ψ, left positive
    theta_l_rad: float = 0.0             # absolute wheel angles (rolling: s = r θ)
    theta_r_rad: float = 0.0
    theta_dot_l_rad_s: float = 0.0
    theta_dot_r_rad_s: float = 0.0
    phi_rad: float = 0.0                 # frame pitch from the vertical, nose-up positive
    phi_dot_rad_s: float = 0.0
    contact: PitchContact = PitchContact.CASTERS
    caster_load_n: float = 0.0           # normal load on the casters (both)
    yaw_rate_rad_s: float = 0.0          # ψ̇ = r (θ̇_r − θ̇_l) / W
    accel_along_m_s2: float = 0.0        # r θ̈ over the last step (including impacts)
    phi_ddot_rad_s2: float = 0.0         # φ̈ over the last step (including impacts)

    @property
    def theta_rad(self) -> float:
        """Mean wheel angle θ = (θ_l + θ_r)/2."""
        return 0.5 * (self.theta_l_rad + self.theta_r_rad)

    @property
    def theta_dot_rad_s(self) -> float:
        """Mean wheel rate θ̇."""
        return 0.5 * (self.theta_dot_l_rad_s + self.theta_dot_r_rad_s)

    @property
    def in_wheelie(self) -> bool:
        """True while the casters are off the ground (free wheelie or on the anti-tip wheels)."""
        return self.contact != PitchContact.CASTERS


class Disturbances(NamedTuple):
    """External generalised forces at a state, N·m, in the terms of (3.7) and the yaw model.

    d_theta_nm = J_θ θ̈ + B_θ θ̇ − τ_θ with τ_θ = motor + rider rim torques: what an observer with
    the exact J_θ, B_θ would estimate as d_θ. It is the sum of gravity, Coulomb rolling loss,
    the helper's push and the pitch coupling m l r (cos(φ_c − α) φ̈ − sin(φ_c − α) φ̇²), which is
    zero on the casters on a uniform slope and is what makes d̂_θ unsteady in a wheelie (§3.4.4).
    d_lat_nm = J_yaw (θ̈_r − θ̈_l) + B_yaw (θ̇_r − θ̇_l) − Δτ (4.8): cross-slope gravity and
    unequal rolling loss.
    """

    d_theta_nm: float
    gravity_theta_nm: float
    rolling_theta_nm: float
    helper_theta_nm: float
    coupling_theta_nm: float
    d_lat_nm: float
    gravity_lat_nm: float
    rolling_lat_nm: float
    along_rad: float        # slope along the chair's heading at the rear wheels
    cross_rad: float        # cross slope at the chair (right side lower positive)


def chair_slopes(state: PlantState, ground: GroundSlope) -> tuple[float, float, float]:
    """(along, cross, caster pitch) seen by the chair at its heading, rad.

    With ψ_rel = ψ − ψ_road, along = α cos ψ_rel + β sin ψ_rel and cross = β cos ψ_rel −
    α sin ψ_rel (small-angle plane: a chair turning right on a right-falling cross slope starts
    rolling downhill).
    """
    a = ground.along_rad
    b = ground.cross_rad
    cp = a if ground.caster_pitch_rad is None else ground.caster_pitch_rad
    rel = state.heading_rad - ground.heading_rad
    if rel == 0.0:
        return a, b, cp
    c = math.cos(rel)
    s = math.sin(rel)
    return a * c + b * s, b * c - a * s, cp * c + b * s


def _forces(p: PlantParameters, st: PlantState, tau_theta: float, push_force_n: float,
            lean_rad: float, alpha: float, beta: float
            ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Terms of the equations of motion at a state.

    Returns (F1, F2, M12, sr, gravity_theta, rolling_theta, helper_theta, gravity_lat,
    rolling_lat) where the pendulum rows read M11 θ̈ + M12 φ̈ = F1, M12 θ̈ + M22 φ̈ = F2 + λ and
    sr = sin(φ_c − α). Viscous terms and τ_θ are included in F1/F2; Δτ is not.
    """
    k = p._k
    r = k.r
    td_l = st.theta_dot_l_rad_s
    td_r = st.theta_dot_r_rad_s
    td = 0.5 * (td_l + td_r)
    phi = st.phi_rad
    phid = st.phi_dot_rad_s
    phi_c = phi - k.phi0 + lean_rad
    rel = phi_c - alpha
    cr = math.cos(rel)
    sr = math.sin(rel)
    ca = math.cos(alpha)
    cb = math.cos(beta)
    sb = math.sin(beta)
    m_total = k.m_total
    # gravity: the whole chair along the path, the body's pendulum torque, and the lateral
    # component on the body CoG, which lies l sin(α − φ_c) ahead of the axle
    grav_theta = -m_total * _G * r * math.sin(alpha)
    grav_phi = k.mgl * cb * math.sin(phi_c)
    yaw_moment = k.m_body * _G * ca * sb * k.l * sr          # = −m g cosα sinβ · (−l sr)
    to_lat = 2.0 * r / k.track                               # yaw moment → d_lat units
    # normal loads: casters from the last contact torque, lateral transfer to the low wheel
    n_c = st.caster_load_n
    n_w = m_total * _G * ca * cb - n_c
    if n_w < 0.0:
        n_w = 0.0
    dn = m_total * _G * ca * sb * k.h_cg / k.track
    n_l = 0.5 * n_w - dn
    n_r = 0.5 * n_w + dn
    if n_l < 0.0:
        n_l = 0.0
    if n_r < 0.0:
        n_r = 0.0
    eps = p.rolling_speed_epsilon_m_s
    cw = p.rolling_coeff_wheel * r
    roll_l = -cw * n_l * math.tanh(r * td_l / eps)
    roll_r = -cw * n_r * math.tanh(r * td_r / eps)
    # casters swivel: drag along their contact point's velocity (v, L_c ψ̇), no cornering force
    v = r * td
    vy = p.caster_ahead_m * r * (td_r - td_l) / k.track
    fc = p.rolling_coeff_caster * n_c / math.sqrt(v * v + vy * vy + eps * eps)
    roll_theta = roll_l + roll_r - fc * v * r
    roll_lat = roll_r - roll_l - to_lat * p.caster_ahead_m * fc * vy
    if push_force_n != 0.0:
        helper_theta = push_force_n * r
        rel_f = phi - alpha
        helper_phi = push_force_n * (p.handle_behind_m * math.sin(rel_f)
                                     - p.handle_above_axle_m * math.cos(rel_f))
    else:
        helper_theta = helper_phi = 0.0
    mlr = k.mlr
    f1 = (tau_theta + grav_theta + roll_theta + helper_theta
          - p.viscous_theta_nm_s_rad * td - mlr * sr * phid * phid)
    f2 = tau_theta + grav_phi + helper_phi - p.pitch_damping_nm_s_rad * phid
    return (f1, f2, -mlr * cr, sr, grav_theta, roll_theta, helper_theta,
            to_lat * yaw_moment, roll_lat)


def disturbances(params: PlantParameters, state: PlantState, ground: GroundSlope,
                 push_force_n: float = 0.0, lean_rad: float = 0.0) -> Disturbances:
    """External torques at `state` in the terms of (3.7) and (4.8); see :class:`Disturbances`.

    The coupling term uses the state's last φ̈ (`phi_ddot_rad_s2`).
    """
    alpha, beta, _ = chair_slopes(state, ground)
    (_, _, m12, sr, g_th, r_th, h_th, g_lat, r_lat) = _forces(
        params, state, 0.0, push_force_n, lean_rad, alpha, beta)
    phid = state.phi_dot_rad_s
    coupling = -m12 * state.phi_ddot_rad_s2 - params._k.mlr * sr * phid * phid
    return Disturbances(
        d_theta_nm=g_th + r_th + h_th + coupling, gravity_theta_nm=g_th, rolling_theta_nm=r_th,
        helper_theta_nm=h_th, coupling_theta_nm=coupling, d_lat_nm=g_lat + r_lat,
        gravity_lat_nm=g_lat, rolling_lat_nm=r_lat, along_rad=alpha, cross_rad=beta)


def initial_state(params: PlantParameters, ground: GroundSlope = LEVEL, speed_m_s: float = 0.0,
                  heading_rad: float = 0.0) -> PlantState:
    """The chair at rest on its casters (or rolling straight at `speed_m_s`) on `ground`."""
    require_range("speed_m_s", speed_m_s, -5.0, 5.0, "m/s")
    k = params._k
    probe = PlantState(heading_rad=heading_rad)
    alpha, beta, caster = chair_slopes(probe, ground)
    # static contact torque: the body's gravity torque that the casters hold, (3.3) with φ̈ = 0
    lam = -k.mgl * math.cos(beta) * math.sin(caster - k.phi0)
    w = speed_m_s / k.r
    return PlantState(heading_rad=heading_rad, theta_dot_l_rad_s=w, theta_dot_r_rad_s=w,
                      phi_rad=caster, caster_load_n=max(lam, 0.0) / params.caster_ahead_m)


#: Fastest the pitch is driven towards a contact, rad/s. Ground that rises faster than this
#: (a step in the course, a road heading that turns the slope under the chair) is climbed at
#: this rate instead of in one impulsive step; smooth ground needs well under 1 rad/s.
PIN_RATE_MAX_RAD_S = 3.0


def _pinned(f1: float, f2: float, j_theta: float, m12: float, j_phi: float, phi: float,
            phid: float, target: float, h: float) -> tuple[float, float, float]:
    """Pitch held on a contact at `target`: returns (θ̈, new φ̇, contact torque λ).

    φ̇ is what brings φ to the target in this step (the ground's own pitch rate once the body
    rests on it; an inelastic impact when it lands), at most PIN_RATE_MAX_RAD_S; θ̈ follows
    from the θ row and λ from the φ row of the equations of motion.
    """
    step = target - phi
    cap = PIN_RATE_MAX_RAD_S * h
    if step > cap:
        step = cap
    elif step < -cap:
        step = -cap
    phid_new = step / h
    phidd = (phid_new - phid) / h
    thdd = (f1 - m12 * phidd) / j_theta
    return thdd, phid_new, m12 * thdd + j_phi * phidd - f2


_CASTERS = PitchContact.CASTERS
_WHEELIE = PitchContact.WHEELIE
_ANTI_TIP = PitchContact.ANTI_TIP


def plant_step(params: PlantParameters, state: PlantState, motor_torque_l_nm: float,
               motor_torque_r_nm: float, rider_torque_l_nm: float, rider_torque_r_nm: float,
               push_force_n: float, ground: GroundSlope, dt: float,
               lean_rad: float = 0.0) -> PlantState:
    """Advance the plant by one integration step `dt` (s); returns the new state.

    Torques per wheel at the wheel, N·m, forward positive: what the motor applies and what the
    rider puts on the pushrim. push_force_n: a helper's push at the handles, parallel to the
    path, N. lean_rad: the rider's shift of the body CoG, positive backward (quasi-static: it
    moves φ_c but its reaction on the frame is neglected). Semi-implicit Euler; keep dt ≤ 2 ms.
    """
    if not dt > 0.0:
        raise ParameterError("dt", dt, "must be > 0 s")
    k = params._k
    alpha, beta, caster = chair_slopes(state, ground)
    tau_l = motor_torque_l_nm + rider_torque_l_nm
    tau_r = motor_torque_r_nm + rider_torque_r_nm
    f1, f2, m12, _, _, _, _, g_lat, r_lat = _forces(
        params, state, tau_l + tau_r, push_force_n, lean_rad, alpha, beta)
    j_theta = k.J_theta
    j_phi = k.J_phi
    phi = state.phi_rad
    phid = state.phi_dot_rad_s
    lo = caster                              # frame on the casters
    hi = caster + params.antitip_pitch_rad   # frame on the anti-tip wheels
    mode = state.contact
    if mode == _CASTERS:
        thdd, phid_new, lam = _pinned(f1, f2, j_theta, m12, j_phi, phi, phid, lo, dt)
        if lam < 0.0:
            mode = _WHEELIE          # the casters would have to pull the body down: lift-off
    elif mode == _ANTI_TIP:
        thdd, phid_new, lam = _pinned(f1, f2, j_theta, m12, j_phi, phi, phid, hi, dt)
        if lam > 0.0:
            mode = _WHEELIE
    if mode == _WHEELIE:
        det = j_theta * j_phi - m12 * m12
        thdd = (j_phi * f1 - m12 * f2) / det
        phid_new = phid + dt * (j_theta * f2 - m12 * f1) / det
        lam = 0.0
        phi_free = phi + dt * phid_new
        if phi_free < lo:            # lands on the casters: inelastic, impulse through (3.2)
            thdd, phid_new, lam = _pinned(f1, f2, j_theta, m12, j_phi, phi, phid, lo, dt)
            mode = _CASTERS
        elif phi_free > hi:          # tips back onto the anti-tip wheels
            thdd, phid_new, lam = _pinned(f1, f2, j_theta, m12, j_phi, phi, phid, hi, dt)
            mode = _ANTI_TIP
    # yaw, referred to the wheel difference: J_yaw δ̈ = Δτ + d_lat − B_yaw δ̇
    td_l = state.theta_dot_l_rad_s
    td_r = state.theta_dot_r_rad_s
    ddd = (tau_r - tau_l + g_lat + r_lat
           - params.viscous_yaw_nm_s_rad * (td_r - td_l)) / k.J_yaw
    td_l_new = td_l + dt * (thdd - 0.5 * ddd)
    td_r_new = td_r + dt * (thdd + 0.5 * ddd)
    r = k.r
    yaw_rate = r * (td_r_new - td_l_new) / k.track
    heading = state.heading_rad + dt * yaw_rate
    v = 0.5 * r * (td_l_new + td_r_new)
    return PlantState(                                  # positional: this is the hot path
        state.x_m + dt * v * math.cos(heading),         # x_m
        state.y_m + dt * v * math.sin(heading),         # y_m
        heading,                                        # heading_rad
        state.theta_l_rad + dt * td_l_new,              # theta_l_rad
        state.theta_r_rad + dt * td_r_new,              # theta_r_rad
        td_l_new,                                       # theta_dot_l_rad_s
        td_r_new,                                       # theta_dot_r_rad_s
        phi + dt * phid_new,                            # phi_rad
        phid_new,                                       # phi_dot_rad_s
        mode,                                           # contact
        lam / params.caster_ahead_m if mode == _CASTERS else 0.0,   # caster_load_n
        yaw_rate,                                       # yaw_rate_rad_s
        0.5 * r * ((td_l_new - td_l) + (td_r_new - td_r)) / dt,     # accel_along_m_s2
        (phid_new - phid) / dt,                         # phi_ddot_rad_s2
    )


class DriveState(NamedTuple):
    """Motors and battery: what the motors apply, their winding temperature, the supply."""

    applied_l_nm: float = 0.0
    applied_r_nm: float = 0.0
    temp_l_c: float = 25.0
    temp_r_c: float = 25.0
    charge_ah: float = 5.4
    supply_voltage_v: float = 24.6
    battery_current_a: float = 0.0


def initial_drive(params: DriveParameters, charge_fraction: float = 0.9,
                  motor_temp_c: float | None = None) -> DriveState:
    """Motors idle at `motor_temp_c` (default ambient), battery at `charge_fraction` of full."""
    require_range("charge_fraction", charge_fraction, 0.0, 1.0)
    temp = params.ambient_c if motor_temp_c is None else motor_temp_c
    require_range("motor_temp_c", temp, -40.0, 200.0, "°C")
    charge = charge_fraction * params.battery_capacity_ah
    return DriveState(temp_l_c=temp, temp_r_c=temp, charge_ah=charge,
                      supply_voltage_v=_open_circuit_v(params, charge)
                      - params.battery_resistance_ohm * params.quiescent_current_a,
                      battery_current_a=params.quiescent_current_a)


def _open_circuit_v(p: DriveParameters, charge_ah: float) -> float:
    frac = charge_ah / p.battery_capacity_ah
    return p.battery_empty_v + (p.battery_full_v - p.battery_empty_v) * frac


def drive_step(params: DriveParameters, state: DriveState, torque_cmd_l_nm: float,
               torque_cmd_r_nm: float, wheel_rate_l_rad_s: float, wheel_rate_r_rad_s: float,
               dt: float) -> DriveState:
    """Advance motors and battery by `dt` (s).

    Applied torque: the command clamped to ±torque_max, through the current loop's first-order
    lag, discretised exactly (ZOH): a ← a + (u − a)(1 − e^(−dt/τ)). Winding current i = τ/k_t
    heats C dT/dt = i² R − (T − T_amb)/R_th. Battery current (P_mech + P_copper)/V plus the
    quiescent draw; regeneration charges it. An empty battery (BMS cut-off) gives no torque and
    0 V.
    """
    if not dt > 0.0:
        raise ParameterError("dt", dt, "must be > 0 s")
    p = params
    lim = p.torque_max_nm
    u_l = -lim if torque_cmd_l_nm < -lim else (lim if torque_cmd_l_nm > lim else torque_cmd_l_nm)
    u_r = -lim if torque_cmd_r_nm < -lim else (lim if torque_cmd_r_nm > lim else torque_cmd_r_nm)
    charge = state.charge_ah
    if charge <= 0.0:
        u_l = u_r = 0.0
    tc = p.time_constant_s
    g = 1.0 - math.exp(-dt / tc) if tc > 0.0 else 1.0
    a_l = state.applied_l_nm + (u_l - state.applied_l_nm) * g
    a_r = state.applied_r_nm + (u_r - state.applied_r_nm) * g
    kt = p.torque_constant_nm_a
    rw = p.winding_resistance_ohm
    copper_l = a_l * a_l * rw / (kt * kt)
    copper_r = a_r * a_r * rw / (kt * kt)
    volts = 0.0
    i_bat = 0.0
    if charge > 0.0:
        power = a_l * wheel_rate_l_rad_s + a_r * wheel_rate_r_rad_s + copper_l + copper_r
        v_prev = state.supply_voltage_v if state.supply_voltage_v > 1.0 else 1.0
        i_bat = power / v_prev + p.quiescent_current_a
        charge = min(charge - i_bat * dt / 3600.0, p.battery_capacity_ah)
        if charge > 0.0:
            volts = _open_circuit_v(p, charge) - p.battery_resistance_ohm * i_bat
        else:
            charge = i_bat = 0.0
    c = p.thermal_capacity_j_k
    rth = p.thermal_resistance_k_w
    amb = p.ambient_c
    return DriveState(a_l, a_r,                                         # applied_l/r_nm
                      state.temp_l_c + dt * (copper_l - (state.temp_l_c - amb) / rth) / c,
                      state.temp_r_c + dt * (copper_r - (state.temp_r_c - amb) / rth) / c,
                      charge, volts, i_bat)                # charge_ah, supply_voltage_v, current
