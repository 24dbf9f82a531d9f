"""Explicit unit conversions between kneetune's protocol units and the opensourceleg SDK's.

kneetune (docs/device-protocol.md): stiffness K in Nm/deg, equilibrium angle theta_e in deg,
damping C in Nm s/deg, knee angle in deg, velocity in deg/s, load in N with compression
positive. The SDK's actuators: set_output_impedance(k [Nm/rad], b [Nm s/rad]),
set_output_position(theta [rad]), output_position [rad], output_velocity [rad/s]; the OSL's
load cell reports fz in N, negative when the leg is loaded (OSL's own FSM examples compare
fz with -fraction * body weight).

The same torque must come out of both unit systems: tau = K (theta_e - theta) - C omega,
so a stiffness per degree becomes a stiffness per radian by multiplying by 180/pi (one
radian is 57.3 degrees of deflection). Note that the SDK's own tables in
opensourceleg.utilities.units (Stiffness.N_m_per_deg = Damping.N_m_per_deg_per_s = pi/180)
scale the other way, like an angle; this module does not use them (tests/test_units.py
shows the difference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

RAD_PER_DEG: Final[float] = math.pi / 180.0
DEG_PER_RAD: Final[float] = 180.0 / math.pi


def stiffness_nm_per_rad(k_nm_per_deg: float) -> float:
    """Nm/deg -> Nm/rad (x 180/pi)."""
    return k_nm_per_deg * DEG_PER_RAD


def stiffness_nm_per_deg(k_nm_per_rad: float) -> float:
    """Nm/rad -> Nm/deg (x pi/180)."""
    return k_nm_per_rad * RAD_PER_DEG


def damping_nms_per_rad(c_nms_per_deg: float) -> float:
    """Nm s/deg -> Nm s/rad (x 180/pi)."""
    return c_nms_per_deg * DEG_PER_RAD


def damping_nms_per_deg(b_nms_per_rad: float) -> float:
    """Nm s/rad -> Nm s/deg (x pi/180)."""
    return b_nms_per_rad * RAD_PER_DEG


def angle_rad(angle_deg: float) -> float:
    return angle_deg * RAD_PER_DEG


def angle_deg(angle_rad_: float) -> float:
    return angle_rad_ * DEG_PER_RAD


def velocity_deg_s(velocity_rad_s: float) -> float:
    return velocity_rad_s * DEG_PER_RAD


def velocity_rad_s(velocity_deg_s_: float) -> float:
    return velocity_deg_s_ * RAD_PER_DEG


def load_n_from_fz(fz_n: float) -> float:
    """OSL load-cell fz (N, negative under load) -> kneetune axial load (N, compression +)."""
    return -fz_n


def fz_from_load_n(load_n: float) -> float:
    """kneetune axial load (N, compression +) -> OSL load-cell fz (N, negative under load)."""
    return -load_n


@dataclass(frozen=True, slots=True)
class SdkImpedance:
    """One phase's impedance in the SDK's units: what the actuator is commanded."""

    k_nm_per_rad: float
    theta_e_rad: float
    b_nms_per_rad: float

    def torque_nm(self, theta_rad: float, omega_rad_s: float) -> float:
        """tau = k (theta_e - theta) - b omega, in Nm."""
        return self.k_nm_per_rad * (self.theta_e_rad - theta_rad) - self.b_nms_per_rad * omega_rad_s


def to_sdk(k_nm_per_deg: float, theta_e_deg: float, c_nms_per_deg: float) -> SdkImpedance:
    """One phase's kneetune parameters -> the SDK's impedance units."""
    return SdkImpedance(
        k_nm_per_rad=stiffness_nm_per_rad(k_nm_per_deg),
        theta_e_rad=angle_rad(theta_e_deg),
        b_nms_per_rad=damping_nms_per_rad(c_nms_per_deg),
    )


def from_sdk(imp: SdkImpedance) -> tuple[float, float, float]:
    """SDK impedance -> (K Nm/deg, theta_e deg, C Nm s/deg)."""
    return (
        stiffness_nm_per_deg(imp.k_nm_per_rad),
        angle_deg(imp.theta_e_rad),
        damping_nms_per_deg(imp.b_nms_per_rad),
    )
