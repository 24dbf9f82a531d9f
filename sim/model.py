"""MJCF of the planar 7-link walker, generated from a Patient's body parameters.

Segments follow Winter's anthropometric proportions of height H and mass M: thigh 0.245 H /
0.100 M, shank 0.246 H / 0.0465 M, foot 0.152 H long / 0.0145 M, ankle height 0.039 H, the
rest of the mass in the trunk (HAT). The prosthetic shank and foot are lighter devices.
The pelvis moves on slide-x and slide-z; trunk pitch is held by a harness-like spring.
Only four spheres (heel and ball of each foot) touch the floor; touch sensors sit on them.
The prosthetic knee has an impedance actuator (gains rewritten per FSM phase), a torque
limit, and a soft extension stop (a deadband tendon spring, so no hard stop flattens the
extension peak). The prosthetic ankle is a passive spring-damper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from sim.patients import Patient

TIMESTEP_S: Final[float] = 0.0025
"""Physics step in s; two steps per 200 Hz controller tick."""
KNEE_TORQUE_LIMIT_NM: Final[float] = 150.0
EXT_STOP_RAD: Final[float] = np.deg2rad(-2.0)
"""Knee angle (rad) below which the soft extension stop pushes back."""
EXT_STOP_NM_PER_RAD: Final[float] = 2000.0
CONTACT_RADIUS_M: Final[float] = 0.02
TRACKING_GAINS: Final[dict[str, tuple[float, float]]] = {
    "i_hip": (1500.0, 60.0),
    "i_knee": (1500.0, 40.0),
    "i_ankle": (250.0, 5.0),
    "p_hip": (1500.0, 60.0),
}
"""(kp Nm/rad, kv Nm s/rad) of the reference-tracking joints for a 75 kg, 1.75 m patient;
scaled by mass x height. Order = actuator order (positions 0-3, velocities 4-7)."""
P_ANKLE_NM_PER_RAD: Final[float] = 600.0
"""Stiffness of the passive prosthetic ankle (scaled by the patient's gain scale and by
Patient.foot_stiffness_scale)."""
P_ANKLE_NMS_PER_RAD: Final[float] = 2.0


@dataclass(frozen=True)
class BodyDims:
    """Segment lengths (m) and masses (kg) of a walker built for one patient."""

    thigh_m: float
    shank_m: float
    foot_m: float
    ankle_h_m: float
    heel_back_m: float
    hat_kg: float
    thigh_kg: float
    shank_kg: float
    foot_kg: float
    p_shank_kg: float
    p_foot_kg: float
    gain_scale: float
    foot_stiffness_scale: float = 1.0

    @property
    def leg_m(self) -> float:
        return self.thigh_m + self.shank_m + self.ankle_h_m


def body_dims(p: Patient) -> BodyDims:
    """Segment dimensions for a patient (Winter proportions, prosthesis mass scaled by H)."""
    h, m = p.height_m, p.body_mass_kg
    thigh_kg, shank_kg, foot_kg = 0.100 * m, 0.0465 * m, 0.0145 * m
    ps = p.prosthesis_mass_scale
    p_shank, p_foot = 2.2 * h / 1.75 * ps, 0.7 * h / 1.75 * ps
    hat = m - 2 * thigh_kg - shank_kg - foot_kg - p_shank - p_foot
    return BodyDims(
        thigh_m=0.245 * h,
        shank_m=0.246 * h,
        foot_m=0.152 * h,
        ankle_h_m=0.039 * h,
        heel_back_m=0.035 * h,
        hat_kg=hat,
        thigh_kg=thigh_kg,
        shank_kg=shank_kg,
        foot_kg=foot_kg,
        p_shank_kg=p_shank,
        p_foot_kg=p_foot,
        gain_scale=(m * h) / (75.0 * 1.75),
        foot_stiffness_scale=p.foot_stiffness_scale,
    )


def _inertial(mass: float, length: float, com_frac: float, rg_frac: float) -> str:
    i = mass * (rg_frac * length) ** 2
    return (
        f'<inertial pos="0 0 {-com_frac * length:.5f}" mass="{mass:.5f}" '
        f'diaginertia="{i:.6f} {i:.6f} {i * 0.1:.6f}"/>'
    )


def _leg(prefix: str, y: float, d: BodyDims, prosthetic: bool, rgba: str) -> str:
    r = CONTACT_RADIUS_M
    zc = -(d.ankle_h_m - r)
    toe = d.foot_m - d.heel_back_m
    ball = 0.47 * toe  # metatarsal heads, ahead of the ankle (m)
    shank_kg = d.p_shank_kg if prosthetic else d.shank_kg
    foot_kg = d.p_foot_kg if prosthetic else d.foot_kg
    ankle = (
        f'<joint name="{prefix}ankle" type="hinge" axis="0 -1 0" '
        f'stiffness="{P_ANKLE_NM_PER_RAD * d.gain_scale * d.foot_stiffness_scale:.1f}" '
        f'damping="{P_ANKLE_NMS_PER_RAD}"/>'
        if prosthetic
        else f'<joint name="{prefix}ankle" type="hinge" axis="0 -1 0" damping="1"/>'
    )
    fi = foot_kg * (0.25 * d.foot_m) ** 2
    return f"""
    <body name="{prefix}thigh" pos="0 {y:.3f} 0">
      <joint name="{prefix}hip" type="hinge" axis="0 -1 0" damping="1"/>
      {_inertial(d.thigh_kg, d.thigh_m, 0.433, 0.323)}
      <geom type="capsule" fromto="0 0 0 0 0 {-d.thigh_m:.4f}" size="0.06" rgba="{rgba}"/>
      <body name="{prefix}shank" pos="0 0 {-d.thigh_m:.4f}">
        <joint name="{prefix}knee" type="hinge" axis="0 1 0" damping="0.2"/>
        {_inertial(shank_kg, d.shank_m, 0.433 if not prosthetic else 0.35, 0.302)}
        <geom type="capsule" fromto="0 0 0 0 0 {-d.shank_m:.4f}"
              size="{0.045 if not prosthetic else 0.025}" rgba="{rgba}"/>
        <body name="{prefix}foot" pos="0 0 {-d.shank_m:.4f}">
          {ankle}
          <inertial pos="{0.3 * toe:.4f} 0 {zc:.4f}" mass="{foot_kg:.4f}"
                    diaginertia="{fi:.6f} {fi:.6f} {fi:.6f}"/>
          <geom type="box" pos="{(toe - d.heel_back_m) / 2:.4f} 0 {zc:.4f}"
                size="{d.foot_m / 2:.4f} 0.045 {r:.4f}" rgba="{rgba}"/>
          <geom name="{prefix}heel" type="sphere" pos="{-d.heel_back_m + r:.4f} 0 {zc:.4f}"
                size="{r}" contype="1" conaffinity="0" rgba="{rgba}"/>
          <geom name="{prefix}ball" type="sphere" pos="{ball:.4f} 0 {zc:.4f}"
                size="{r}" contype="1" conaffinity="0" rgba="{rgba}"/>
          <site name="{prefix}heel_s" pos="{-d.heel_back_m + r:.4f} 0 {zc:.4f}"
                size="{1.6 * r}"/>
          <site name="{prefix}ball_s" pos="{ball:.4f} 0 {zc:.4f}" size="{1.6 * r}"/>
        </body>
      </body>
    </body>"""


def build_mjcf(p: Patient, slope_deg: float = 0.0) -> str:
    """MJCF text of the walker for patient p on a floor rising by slope_deg (deg) along +x."""
    d = body_dims(p)
    g = d.gain_scale
    hat_c = 0.17 * p.height_m
    hat_i = d.hat_kg * (0.15 * p.height_m) ** 2
    side = 1.0 if p.side == "right" else -1.0
    y_i, y_p = -0.09 * side, 0.09 * side
    ctrl = ""
    for j, (kp, _) in TRACKING_GAINS.items():
        ctrl += f'<position name="{j}_pos" joint="{j}" kp="{kp * g:.2f}"/>\n'
    for j, (_, kv) in TRACKING_GAINS.items():
        ctrl += f'<velocity name="{j}_vel" joint="{j}" kv="{kv * g:.2f}"/>\n'
    lim = KNEE_TORQUE_LIMIT_NM
    ctrl += (
        f'<general name="p_knee" joint="p_knee" gaintype="fixed" biastype="affine" '
        f'gainprm="100" biasprm="0 -100 -1" forcelimited="true" '
        f'forcerange="{-lim} {lim}" ctrllimited="false"/>\n'
    )
    return f"""<mujoco model="kneetune_walker_{p.name}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" solver="Newton" iterations="30"
          ls_iterations="10"/>
  <default><geom contype="0" conaffinity="0" friction="1 0.005 0.0001"/></default>
  <worldbody>
    <light pos="0 -3 4" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="500 3 0.1" euler="0 {-np.deg2rad(slope_deg):.6f} 0"
          contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>
    <body name="pelvis" pos="0 0 {d.leg_m:.4f}">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" stiffness="3000" damping="300"/>
      <inertial pos="0 0 {hat_c:.4f}" mass="{d.hat_kg:.4f}"
                diaginertia="{hat_i:.5f} {hat_i:.5f} {hat_i * 0.3:.5f}"/>
      <geom type="capsule" fromto="0 0 0.05 0 0 {0.30 * p.height_m:.4f}" size="0.13"
            rgba="0.5 0.6 0.8 1"/>
      {_leg("i_", y_i, d, False, "0.9 0.7 0.6 1")}
      {_leg("p_", y_p, d, True, "0.3 0.3 0.35 1")}
    </body>
  </worldbody>
  <tendon>
    <fixed name="p_knee_stop" stiffness="{EXT_STOP_NM_PER_RAD * g:.2f}"
           springlength="{EXT_STOP_RAD:.5f} 10"><joint joint="p_knee" coef="1"/></fixed>
  </tendon>
  <actuator>
{ctrl}  </actuator>
  <sensor>
    <touch name="i_heel_t" site="i_heel_s"/><touch name="i_ball_t" site="i_ball_s"/>
    <touch name="p_heel_t" site="p_heel_s"/><touch name="p_ball_t" site="p_ball_s"/>
  </sensor>
</mujoco>"""
