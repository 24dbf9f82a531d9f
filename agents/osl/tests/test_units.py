"""Unit conversions between kneetune's protocol units and the opensourceleg SDK's."""

from __future__ import annotations

import math

import pytest
from opensourceleg.utilities import units as sdk_units

from osl_agent import units as u
from osl_agent.config import load_config
from osl_agent.params import Bounds, Params


def test_stiffness_and_damping_scale_by_180_over_pi() -> None:
    assert u.stiffness_nm_per_rad(1.0) == pytest.approx(57.29577951308232)
    assert u.damping_nms_per_rad(0.1) == pytest.approx(5.729577951308232)
    # the OSL's FSM example: knee early stance K 99.372 Nm/rad, B 3.180 Nm s/rad
    assert u.stiffness_nm_per_deg(99.372) == pytest.approx(1.7344, abs=1e-4)
    assert u.damping_nms_per_deg(3.180) == pytest.approx(0.05550, abs=1e-5)


@pytest.mark.parametrize("x", [-12.5, 0.0, 0.013, 4.0, 60.0])
def test_round_trips(x: float) -> None:
    assert u.stiffness_nm_per_deg(u.stiffness_nm_per_rad(x)) == pytest.approx(x)
    assert u.damping_nms_per_deg(u.damping_nms_per_rad(x)) == pytest.approx(x)
    assert u.angle_deg(u.angle_rad(x)) == pytest.approx(x)
    assert u.velocity_deg_s(u.velocity_rad_s(x)) == pytest.approx(x)
    assert u.load_n_from_fz(u.fz_from_load_n(x)) == x
    assert u.from_sdk(u.to_sdk(x, x, x)) == pytest.approx((x, x, x))


def test_the_same_torque_in_both_unit_systems() -> None:
    """tau = K (theta_e - theta) - C omega gives the same Nm in deg units and rad units."""
    k_deg, th_e_deg, c_deg = 3.0, 15.0, 0.06
    theta_deg, omega_deg_s = 4.0, 120.0
    tau_deg_units = k_deg * (th_e_deg - theta_deg) - c_deg * omega_deg_s
    imp = u.to_sdk(k_deg, th_e_deg, c_deg)
    tau_rad_units = imp.torque_nm(u.angle_rad(theta_deg), u.velocity_rad_s(omega_deg_s))
    assert tau_rad_units == pytest.approx(tau_deg_units)  # 33 - 7.2 = 25.8 Nm
    assert tau_rad_units == pytest.approx(25.8)


def test_the_sdk_unit_table_is_not_used_for_stiffness() -> None:
    """opensourceleg.utilities.units scales Nm/deg like an angle (x pi/180): 1 Nm/deg would
    become 0.01745 Nm/rad instead of 57.3. The agent converts explicitly (osl_agent.units)."""
    sdk = sdk_units.convert_to_default(1.0, sdk_units.Stiffness.N_m_per_deg)
    assert sdk == pytest.approx(math.pi / 180)
    assert u.stiffness_nm_per_rad(1.0) == pytest.approx(1.0 / sdk)
    # angles agree with the SDK's table
    assert u.angle_rad(45.0) == pytest.approx(
        sdk_units.convert_to_default(45.0, sdk_units.Position.deg)
    )


def test_load_sign_follows_the_osl_load_cell() -> None:
    """The OSL's fz is negative when the leg carries weight; kneetune's load is positive."""
    assert u.load_n_from_fz(-700.0) == 700.0
    assert u.fz_from_load_n(700.0) == -700.0


def test_params_convert_per_phase() -> None:
    safe = load_config().safe()
    swf = safe.sdk(2)
    assert swf.k_nm_per_rad == pytest.approx(0.69 * 180 / math.pi)
    assert swf.theta_e_rad == pytest.approx(math.radians(60.0))
    assert swf.b_nms_per_rad == pytest.approx(0.0011 * 180 / math.pi)
    assert Params.from_wire(safe.to_wire()) == safe


def test_the_hardware_path_wires_up_on_the_sdks_offline_devices() -> None:
    """OslKnee builds the SDK's OpenSourceLeg (actuator + load cell), starts it, reads and
    commands it; here on offline devices, whose readings are the SDK's constants."""
    import numpy as np

    from osl_agent.config import HardwareConfig
    from osl_agent.knee import OslKnee

    hw = HardwareConfig(
        loadcell_calibration=np.eye(6).tolist(), knee_sign=-1.0, knee_offset_deg=3.0
    )
    knee = OslKnee(hw, 200.0, offline=True)
    knee.start()
    r = knee.read()
    assert r.knee_angle_rad == pytest.approx(u.angle_rad(3.0))  # sign * 0 + offset
    assert r.fz_n == 0.0 and r.winding_temperature_c == 25.0
    knee.command(u.to_sdk(2.0, 10.0, 0.05), u.angle_rad(10.0))
    assert knee.out.commands == 1
    knee.stop()
    with pytest.raises(ValueError, match="6x6 calibration"):
        OslKnee(HardwareConfig(), 200.0, offline=True)


def test_a_bound_violation_prints_the_real_value() -> None:
    row = (1.0, 40.0, 0.1)
    lower = Params(rows=(row, row, row, row))
    upper = Params(rows=((2.0, 56.0, 0.2),) * 4)
    bad = Params(rows=(row, (1.0, 56.000001, 0.1), row, row))
    assert Bounds(lower=lower, upper=upper).violations(bad) == [
        "STE.theta_e_deg=56.000001 outside [40, 56]"  # not "56 outside [40, 56]"
    ]
