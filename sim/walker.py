"""The physics loop: a MuJoCo walker whose prosthetic knee runs FSM impedance control.

One controller tick is 5 ms (200 Hz, the device rate) = CONTROL_DT_S / TIMESTEP_S physics
steps via mj_step(nstep). Per tick, Python only: advances the gait clock, copies two reference table
rows into ctrl, reads knee angle, velocity and foot loads, runs the phase detector and, at a
phase change, rewrites the prosthetic knee actuator's gains so that MuJoCo evaluates
tau = K (theta_e - theta) - C omega natively every physics step.

Gait clock: runs on time at the patient's period, is resynchronised at the intact heel
strike and holds terminal swing until the intact foot touches down. The prosthetic hip
follows the same hip reference half a cycle later. The intact knee is compliant during its
stance (weight acceptance) and stiff in swing.

Sound side (Patient.sound_side = "transfemoral"; docs/dev/sim.md "The sound side"): the
intact hip, knee and ankle tables are time-warped so that their stance lasts
sound_stance_frac of the cycle (sim.reference.warp_reference), the prosthetic hip runs
sound_p_hip_lead of a cycle further ahead, and the clock runs at sound_clock_scale x the
period (with the terminal-swing hold the walked cycle is then 4-8 % shorter than the
cadence's, where the reference sound side walks 10-17 % longer). Each
cycle then also carries the sound knee angle and sound-foot load. The default sound side
("reference") takes none of these branches: it walks bit for bit as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import mujoco
import numpy as np
from numpy.typing import NDArray

from plant.types import GaitCycle
from sim.fsm import STE, STF, SWE, FSMConfig, PhaseDetector
from sim.model import TIMESTEP_S, body_dims, build_mjcf
from sim.patients import MAX_OFFSET_DEG, MAX_PERIOD_JITTER, Patient
from sim.reference import TABLE_SIZE, build_reference, warp_reference

CONTROL_DT_S: Final[float] = 0.005
POSE_EVERY: Final[int] = 7
"""Record body poses every 7th tick (about 29 Hz) when poses are requested."""
RAMP_HIP_PER_DEG: Final[float] = 0.6
"""Hip reference offset (deg) per deg of floor slope (ascent flexes the hip more)."""
RAMP_ANKLE_PER_DEG: Final[float] = 0.5
"""Intact ankle reference offset (deg, dorsiflexion +) per deg of floor slope."""
_R2D: Final[float] = 180.0 / np.pi
_D2R: Final[float] = np.pi / 180.0


@dataclass(frozen=True, slots=True)
class WalkerConfig:
    """Gains of the intact side and clock settings (Nm/rad, Nm s/rad, fractions of a cycle).

    The intact knee is compliant in its stance (knee_stance_*) so that the prosthetic leg
    takes real weight in double support (weight acceptance) and stiff in swing. The clock
    holds at hold_at_s until the intact foot touches down, resynchronises at an intact heel
    strike after resync_after_s, and runs at clock_scale x the patient's period. Cycles
    shorter than min_cycle_periods or longer than max_cycle_periods periods are flagged
    incomplete; a pelvis below fall_height_frac of leg length is a fall.

    Transfemoral sound side only (Patient.sound_side): the intact references' stance lasts
    sound_stance_frac of the cycle (the reference's 60 % warped), the prosthetic hip leads its
    usual half-cycle offset by sound_p_hip_lead cycles, and the clock period is scaled by
    sound_clock_scale (with the hold the walked cycle is then 4-8 % shorter than the cadence's).
    """

    knee_stance_kp: float = 400.0
    knee_stance_kv: float = 18.0
    knee_swing_kp: float = 1500.0
    knee_swing_kv: float = 40.0
    stance_end_s: float = 0.6
    hold_at_s: float = 0.97
    resync_after_s: float = 0.9
    warmup_cycles: int = 3
    fall_height_frac: float = 0.6
    max_cycle_periods: float = 2.5
    min_cycle_periods: float = 0.6
    clock_scale: float = 1.0
    p_hip_swing_flexion_deg: float = 5.0
    sound_stance_frac: float = 0.65
    sound_p_hip_lead: float = 0.05
    sound_clock_scale: float = 0.85


def _swing_bump(amp_deg: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Extra hip flexion (rad) over a leg's swing (55-100 % of its cycle), and d/ds."""
    z = np.arange(TABLE_SIZE, dtype=np.float64) / TABLE_SIZE
    u = np.clip((z - 0.55) / 0.45, 0.0, 1.0)
    a = np.deg2rad(amp_deg)
    return a * np.sin(np.pi * u) ** 2, a * np.pi / 0.45 * np.sin(2 * np.pi * u) * (u > 0) * (u < 1)


class Walker:
    """The simulated person; produces prosthetic-side GaitCycles (see plant.types.GaitCycle)."""

    def __init__(
        self,
        patient: Patient,
        slope_deg: float = 0.0,
        seed: int = 0,
        fsm_config: FSMConfig | None = None,
        config: WalkerConfig | None = None,
        record_poses: bool = False,
        timestep_s: float = TIMESTEP_S,
        record_sound: bool = False,
    ) -> None:
        self.patient = patient
        self.cfg = config or WalkerConfig()
        self.slope_rad = float(np.deg2rad(slope_deg))
        self.m = mujoco.MjModel.from_xml_string(build_mjcf(patient, slope_deg))
        self.m.opt.timestep = timestep_s
        self._nsub = round(CONTROL_DT_S / timestep_s)
        self.d = mujoco.MjData(self.m)
        self.dims = body_dims(patient)
        self.bw_n = patient.body_weight_n
        self.fsm = PhaseDetector(self.bw_n, fsm_config)
        self._sound = patient.sound_side == "transfemoral"
        self._clock_period_s = patient.period_s * self.cfg.clock_scale
        if self._sound:
            self._clock_period_s *= self.cfg.sound_clock_scale
        self.record_poses = record_poses
        self.body_names = [self.m.body(i).name for i in range(1, self.m.nbody)]
        self._rng = np.random.default_rng([patient.seed, seed])
        ramp = float(slope_deg)
        ref = build_reference(
            hip_offset_deg=patient.hip_offset_deg + RAMP_HIP_PER_DEG * ramp,
            hip_scale=patient.hip_scale,
            knee_scale=patient.knee_scale,
            ankle_offset_deg=patient.ankle_offset_deg + RAMP_ANKLE_PER_DEG * ramp,
        )
        half = TABLE_SIZE // 2
        if self._sound:
            half += round(self.cfg.sound_p_hip_lead * TABLE_SIZE)
        swing = patient.p_hip_swing_flexion_deg
        bump, bump_d = _swing_bump(self.cfg.p_hip_swing_flexion_deg if swing is None else swing)
        p_hip = np.roll(ref.hip, -half) + np.roll(bump, -half)
        if patient.socket_flexion_deg != 0.0:
            p_hip = p_hip + patient.socket_flexion_deg * _D2R
        p_hip_d = np.roll(ref.hip_d, -half) + np.roll(bump_d, -half)
        self._stance_end = self.cfg.stance_end_s
        self._record_sound = self._sound or record_sound
        """Fill the cycles' sound-side arrays (always for a transfemoral sound side; on
        request for the reference one: measuring it does not change how it walks)."""
        if self._sound:
            ref = warp_reference(ref, self.cfg.sound_stance_frac)
            self._stance_end = self.cfg.sound_stance_frac
        self._pos = np.stack([ref.hip, ref.knee, ref.ankle, p_hip], axis=1)
        self._vel = np.stack([ref.hip_d, ref.knee_d, ref.ankle_d, p_hip_d], axis=1)
        self._tab = np.empty((TABLE_SIZE, 8))
        """ctrl rows for this intact cycle: reference + offsets (rad), velocity (rad/s)."""
        j = self.m.joint
        self._qx, self._qz = j("root_x").qposadr[0], j("root_z").qposadr[0]
        self._qk, self._vk = j("p_knee").qposadr[0], j("p_knee").dofadr[0]
        self._qik = j("i_knee").qposadr[0]
        self._ik_act = self.m.actuator("i_knee_pos").id
        self._ik_vel = self.m.actuator("i_knee_vel").id
        self._pk_act = self.m.actuator("p_knee").id
        self._g = self.dims.gain_scale
        self._knee_gains = np.zeros((4, 3))
        self._dirty = False
        self._running = False
        self.t_s = 0.0
        self._tick = 0
        self._buf: list[tuple[float, float, float, float, int]] | None = None
        self._sbuf: list[tuple[float, float]] = []
        self._poses: list[NDArray[np.float64]] = []
        self._t_hs = 0.0
        self.cycle_index = 0
        self.falls = 0
        self._init_state()

    # ----------------------------------------------------------------- set-up
    def _init_state(self) -> None:
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        q = self._pos[0]
        j = m.joint
        init = {"i_hip": q[0], "i_knee": q[1], "i_ankle": q[2], "p_hip": q[3],
                "p_knee": np.deg2rad(6.0), "p_ankle": 0.0}  # fmt: skip
        for name, val in init.items():
            d.qpos[j(name).qposadr[0]] = val
        mujoco.mj_kinematics(m, d)
        lowest = min(d.geom_xpos[m.geom(n).id][2] for n in ("i_heel", "i_ball", "p_heel", "p_ball"))
        d.qpos[self._qz] = -(lowest - 0.02) - 0.002
        d.qvel[j("root_x").dofadr[0]] = 0.9 * self.dims.leg_m / 0.9 * 1.1 / self.patient.period_s
        mujoco.mj_forward(m, d)
        self.fsm.reset(self.t_s, phase=STE)
        self._s = 0.0
        self._inv_t = 1.0 / self._clock_period_s
        self._offs = np.zeros(4)
        self._refresh_tab()
        self._intact_stance = True
        self._set_intact_knee(stance=True)
        self._il_prev = 1e9
        self._apply_knee(STE)

    def _set_intact_knee(self, stance: bool) -> None:
        c, g = self.cfg, self._g
        kp = (c.knee_stance_kp if stance else c.knee_swing_kp) * g
        kv = (c.knee_stance_kv if stance else c.knee_swing_kv) * g
        m = self.m
        m.actuator_gainprm[self._ik_act, 0] = kp
        m.actuator_biasprm[self._ik_act, 1] = -kp
        m.actuator_gainprm[self._ik_vel, 0] = kv
        m.actuator_biasprm[self._ik_vel, 2] = -kv
        self._intact_stance = stance

    def set_impedance(self, params: NDArray[np.float64]) -> None:
        """Use a (4, 3) array of (K Nm/deg, theta_e deg, C Nm s/deg) per phase from now on.

        Safe to call from another thread while run() is walking (an emergency reset): the
        new gains are swapped in as one array and written to the actuator by the physics
        thread at its next 5 ms tick (or at once when the walker is idle).
        """
        a = np.asarray(params, dtype=np.float64)
        self._knee_gains = np.stack([a[:, 0] * _R2D, a[:, 1] * _D2R, a[:, 2] * _R2D], axis=1)
        self._dirty = True
        if not self._running:
            self._dirty = False
            self._apply_knee(self.fsm.phase)

    def _apply_knee(self, phase: int) -> None:
        kp, th, kv = self._knee_gains[phase]
        a, m = self._pk_act, self.m
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kv
        self.d.ctrl[a] = th

    def _new_intact_cycle(self) -> None:
        v = self.patient.variability
        if v <= 0.0:
            self._inv_t = 1.0 / self._clock_period_s
            self._offs[:] = 0.0
        else:
            jt, jo = MAX_PERIOD_JITTER * v, MAX_OFFSET_DEG * v * _D2R
            r = self._rng.standard_normal(5) * 0.5
            jitter = 1.0 + float(np.clip(r[0] * jt, -jt, jt))
            self._inv_t = 1.0 / (self._clock_period_s * jitter)
            self._offs[:] = np.clip(r[1:] * jo, -jo, jo)
        self._refresh_tab()

    def _refresh_tab(self) -> None:
        self._tab[:, :4] = self._pos + self._offs
        self._tab[:, 4:] = self._vel * self._inv_t

    # ------------------------------------------------------------------- loop
    def run(self, n_cycles: int, discard: int = 0) -> list[GaitCycle]:
        """Walk until n_cycles prosthetic cycles (after `discard` more) have completed.

        A cycle ending in a fall or running too long is returned flagged and the walker is
        restarted (its next warm-up cycles are discarded).
        """
        m, d, cfg = self.m, self.d, self.cfg
        ctrl, qpos, qvel, sens = d.ctrl, d.qpos, d.qvel, d.sensordata
        tab = self._tab
        fsm, step = self.fsm, mujoco.mj_step
        qk, vk, qx, qz = self._qk, self._vk, self._qx, self._qz
        nsub, dt, N = self._nsub, CONTROL_DT_S, TABLE_SIZE
        thr = 0.15 * self.bw_n
        fall_h = cfg.fall_height_frac * self.dims.leg_m - self.dims.leg_m
        tan_sl = np.tan(self.slope_rad)
        max_dur = cfg.max_cycle_periods * self.patient.period_s
        out: list[GaitCycle] = []
        skip = discard
        buf, poses, t_hs = self._buf, self._poses, self._t_hs
        tick = self._tick
        phase = fsm.phase
        t = self.t_s
        hold, hold_on = cfg.hold_at_s, cfg.hold_at_s < 1.0
        resync, stance_end = cfg.resync_after_s, self._stance_end
        sound, sbuf, qik = self._record_sound, self._sbuf, self._qik
        s, inv_t, il_prev = self._s, self._inv_t, self._il_prev
        record_poses = self.record_poses
        self._running = True
        while len(out) < n_cycles:
            if self._dirty:
                self._dirty = False
                self._apply_knee(phase)
            s = s + dt * inv_t
            if hold_on and s >= hold and il_prev < thr:
                s = hold
            elif s >= 1.0:
                s -= 1.0
                self._set_intact_knee(stance=True)
                self._new_intact_cycle()
                inv_t = self._inv_t
            idx = int(s * N)
            if idx >= N:
                idx = N - 1
            ctrl[0:8] = tab[idx]
            if s >= stance_end and self._intact_stance:
                self._set_intact_knee(stance=False)
            step(m, d, nsub)
            t += dt
            tick += 1
            sd = sens.tolist()
            il = sd[0] + sd[1]
            if s > resync and il > thr >= il_prev:
                s = 0.0
                self._set_intact_knee(stance=True)
                self._new_intact_cycle()
                inv_t = self._inv_t
            il_prev = il
            ang = float(qpos[qk]) * _R2D
            vel = float(qvel[vk]) * _R2D
            load = sd[2] + sd[3]
            ph = fsm.update(t, ang, vel, load)
            if ph != phase:
                self._apply_knee(ph)
                if ph == STF:
                    if buf is not None and len(buf) > 2:
                        if skip > 0:
                            skip -= 1
                        else:
                            out.append(self._cycle(buf, poses, t - t_hs, frozenset(), sbuf))
                    buf, poses, t_hs = [], [], t
                    if sound:
                        sbuf = []
                phase = ph
            if buf is not None:
                buf.append((t, ang, vel, load, ph))
                if sound:
                    sbuf.append((float(qpos[qik]) * _R2D, il))
                if record_poses and tick % POSE_EVERY == 0:
                    poses.append(np.concatenate([d.xpos[1:], d.xquat[1:]], axis=1))
            fell = qpos[qz] - (qpos[qx] * tan_sl) < fall_h
            if fell or (buf is not None and t - t_hs > max_dur):
                flags = {"fall", "incomplete"} if fell else {"incomplete"}
                if fell:
                    self.falls += 1
                if buf:
                    if fsm.phase != SWE or len({b[4] for b in buf}) < 4:
                        flags.add("missing_phase")
                    out.append(self._cycle(buf, poses, t - t_hs, frozenset(flags), sbuf))
                self.t_s = t
                self._init_state()
                s, inv_t, il_prev = self._s, self._inv_t, self._il_prev
                buf, poses, phase, skip = None, [], fsm.phase, cfg.warmup_cycles
                sbuf = []
        self._s, self._il_prev = s, il_prev
        self._running = False
        if self._dirty:
            self._dirty = False
            self._apply_knee(fsm.phase)
        self.t_s, self._tick = t, tick
        self._buf, self._poses, self._t_hs, self._sbuf = buf, poses, t_hs, sbuf
        return out

    def _cycle(
        self,
        buf: list[tuple[float, float, float, float, int]],
        poses: list[NDArray[np.float64]],
        duration_s: float,
        flags: frozenset[str],
        sbuf: list[tuple[float, float]],
    ) -> GaitCycle:
        a = np.array(buf, dtype=np.float64)
        keep = self._record_sound and len(sbuf) == len(buf)
        snd = np.array(sbuf, dtype=np.float64) if keep else None
        ph = a[:, 4].astype(np.int8)
        if len(np.unique(ph)) < 4:
            flags = flags | {"missing_phase"}
        if duration_s < self.cfg.min_cycle_periods * self.patient.period_s:
            flags = flags | {"incomplete"}  # a stumble or scuff, not a stride
        self.cycle_index += 1
        return GaitCycle(
            index=self.cycle_index - 1,
            t_s=a[:, 0].copy(),
            knee_angle_deg=a[:, 1].copy(),
            knee_velocity_deg_s=a[:, 2].copy(),
            load_n=a[:, 3].copy(),
            phase=ph,
            duration_s=float(duration_s),
            flags=flags,
            body_weight_n=self.bw_n,
            poses=np.stack(poses) if (self.record_poses and poses) else None,
            sound_knee_angle_deg=None if snd is None else snd[:, 0].copy(),
            sound_load_n=None if snd is None else snd[:, 1].copy(),
        )
