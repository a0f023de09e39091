"""What a simulated motor node does in DAMPING: its own speed loop to rest (pure, L1).

A hub-motor controller's DAMPING mode needs nothing from the daemon: it drives its wheel's
speed to zero with its own encoder. Pure viscous damping (τ = −k ω) would let a chair run
down a ramp at the speed where k ω equals the slope's pull (4 m/s for a 150 kg chair on
0.12 rad at k = 2 N·m·s/rad), so the node runs a PI loop on the wheel rate, which holds the
wheel where it came to rest — a hill-hold, as power-assist products do when the rider lets
go (docs/protocol.md, "What a motor node does"):

    τ = −k_p ω − k_i ∫ ω dt,     |τ| ≤ τ_max, the integral clamped so that |k_i ∫ω| ≤ τ_max

With the default gains and a wheel carrying half of J_θ ≈ 6.5–16.5 kg·m², the loop's poles
have ω_n = √(k_i / J_w) ≈ 3.1–5 rad/s and ζ = k_p / (2 √(k_i J_w)) ≈ 0.6–0.95: a rolling
chair is brought to rest within about a second, and a 26 N·m pull per wheel (150 kg on
0.12 rad) is held after the wheel turned 26/80 rad, about 0.1 m; a parked chair then stays
at that count (the integral), with no creep. A slope steeper than the motors'
torque can hold (τ_max per wheel) still rolls, at the speed where the saturated loop
balances it.
"""

from __future__ import annotations

from dataclasses import dataclass

from hfmcd.types import require_range

DAMPING_KP_NM_S_RAD = 30.0
DAMPING_KI_NM_RAD = 80.0


@dataclass(frozen=True, slots=True)
class SpeedHold:
    """The DAMPING loop of one wheel: ``step(integral_rad, omega_rad_s, dt_s) -> (integral_rad, torque_nm)``.

    ``integral_rad`` is ∫ω dt since DAMPING began (0 at its start); ``omega_rad_s`` the
    wheel's rate; the torque is the wheel's, forward positive, within ``max_torque_nm``.
    """

    kp_nm_s_rad: float = DAMPING_KP_NM_S_RAD
    ki_nm_rad: float = DAMPING_KI_NM_RAD
    max_torque_nm: float = 30.0

    def __post_init__(self) -> None:
        require_range("kp_nm_s_rad", self.kp_nm_s_rad, 0.0, 500.0, "N·m·s/rad")
        require_range("ki_nm_rad", self.ki_nm_rad, 0.0, 1000.0, "N·m/rad")
        require_range("max_torque_nm", self.max_torque_nm, 0.0, 80.0, "N·m")

    def step(self, integral_rad: float, omega_rad_s: float, dt_s: float) -> tuple[float, float]:
        lim = self.max_torque_nm
        integral = integral_rad + omega_rad_s * dt_s
        if self.ki_nm_rad > 0.0:
            bound = lim / self.ki_nm_rad          # anti-windup: the integral term alone saturates
            integral = min(max(integral, -bound), bound)
        torque = -self.kp_nm_s_rad * omega_rad_s - self.ki_nm_rad * integral
        return integral, min(max(torque, -lim), lim)
