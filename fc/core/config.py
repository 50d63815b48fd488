"""The one mapping from a parameter set (ids of :mod:`common.parameters`) to the controller,
the plant and the planner: the FC (``Flight.reload_params``), the offline tuner and
``quad-sitl`` all call :func:`configs_from_params`, so a `.parm` flies the same everywhere.

Pure: no I/O, no clock. The airframe's part is ``common.airframe.airframe_from_params``, which
the plant process calls on the same parameter set: the controller's model is that airframe.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from common.airframe import QuadParams, airframe_from_params
from common.parameters import AttError, MixerMode, SwitchingMode, check_value, defaults
from fc.core.control import SWITCHING_NAMES, ControllerConfig
from fc.core.controllers import controller_of_params, gains_from_params
from fc.core.estimator import EstimatorConfig
from fc.core.guidance import GuidanceConfig
from fc.core.shaping import ShapingLimits

FloatArray = npt.NDArray[np.float64]

SWITCHING_MODES = SWITCHING_NAMES
"""``ControllerConfig.switching``'s names, by SMC_SW_MODE value (SWITCHING_MODES[v] flies
for SMC_SW_MODE v): the parameter's declared choices, lower case."""


@dataclass(frozen=True)
class VehicleConfig:
    """What a parameter set means: the controller's gains (18, ``fc.core.control`` layout) and
    switches, the plant it flies (and the controller's model of it), the planner's speeds."""

    gains: FloatArray
    ctrl: ControllerConfig
    plant: QuadParams
    guidance: GuidanceConfig
    values: Mapping[str, float]
    """Every declared id with the value used (the set's own or the declared default)."""
    shaping: ShapingLimits = ShapingLimits()
    """The envelope of shaped external targets (offboard, goto): the MPC_* parameters."""
    shape_offboard: bool = True
    """OFB_SHAPE: offboard targets shaped (True) or flown as raw steps."""


def checked_params(values: Mapping[str, float]) -> dict[str, float]:
    """Every declared parameter: ``values`` over the declared defaults, each checked.

    Raises ValueError naming the id, the value and its allowed range for a value outside its
    declaration, and naming the id for one that is not declared."""
    out = defaults()
    for name, value in values.items():
        check_value(name, value)
        out[name] = float(value)
    return out


def controller_model(plant: QuadParams) -> QuadParams:
    """What the controller believes of the vehicle: the airframe, with the simulation's own
    switches (motor lag, the rigid-body reading) left at the paper's (the law is derived
    without them)."""
    return replace(plant, tau_motor_s=0.0, rigid_body=False)


def configs_from_params(values: Mapping[str, float]) -> VehicleConfig:
    """The controller, plant and guidance configuration a parameter set declares.

    ``values`` maps parameter ids to values (a `.parm` file's, the FC registry's); a missing id
    takes its declared default. Ids that configure the vehicle's services (failsafes, geofence,
    link timeouts) are checked here and read by those services."""
    v = checked_params(values)
    plant = airframe_from_params(v)
    kind = controller_of_params(v)
    ctrl = ControllerConfig(
        kind=kind, switching=SwitchingMode(int(v["SMC_SW_MODE"])).name.lower(),
        bl_phi=v["SMC_BL_PHI"],
        adaptive=v["SMC_ADAPT"] > 0.5, ad_gamma=v["SMC_AD_GAMMA"], ad_eps=v["SMC_AD_EPS"],
        ad_sigma=v["SMC_AD_SIGMA"], ad_kmax=v["SMC_AD_KMAX"],
        tilt_max_rad=math.radians(v["MPC_TILTMAX_AIR"]), thr_min_frac=v["MPC_THR_MIN"],
        thr_max_frac=v["MPC_THR_MAX"], thr_hover_frac=v["MPC_THR_HOVER"],
        att_error=AttError(int(v["SMC_ATT_ERR"])).name.lower(),
        mixer=MixerMode(int(v["CA_DESAT"])).name.lower(),
        rate_max_radps=(math.radians(v["MC_ROLLRATE_MAX"]), math.radians(v["MC_PITCHRATE_MAX"]),
                        math.radians(v["MC_YAWRATE_MAX"])),
        vel_max_mps=(v["MPC_XY_VEL_MAX"], v["MPC_Z_VEL_MAX_UP"], v["MPC_Z_VEL_MAX_DN"]),
        rate_hz=v["CTRL_RATE_HZ"], model=controller_model(plant))
    shaping = ShapingLimits(
        xy_vel_max_mps=v["MPC_XY_VEL_MAX"], z_vel_up_mps=v["MPC_Z_VEL_MAX_UP"],
        z_vel_dn_mps=v["MPC_Z_VEL_MAX_DN"], acc_hor_mps2=v["MPC_ACC_HOR"],
        acc_up_mps2=v["MPC_ACC_UP_MAX"], acc_dn_mps2=v["MPC_ACC_DOWN_MAX"],
        jerk_mps3=v["MPC_JERK_AUTO"], yaw_rate_max_radps=math.radians(v["MPC_YAWRAUTO_MAX"]))
    # NAV_TRAJ 1 plans within the same envelope as shaped targets.
    guidance = GuidanceConfig(
        takeoff_speed_mps=v["NAV_TKO_SPD"], land_speed_mps=v["NAV_LND_SPD"],
        cruise_speed_mps=v["NAV_CRUISE_SPD"], settle_s=v["NAV_SETTLE_S"],
        rtl_alt_m=v["RTL_RETURN_ALT"], traj=int(v["NAV_TRAJ"]),
        xy_cruise_mps=v["MPC_XY_CRUISE"], traj_p=v["MPC_XY_TRAJ_P"],
        acc_rad_m=v["NAV_ACC_RAD"], limits=shaping)
    gains = gains_from_params(v, kind)
    return VehicleConfig(gains, ctrl, plant, guidance, v, shaping, v["OFB_SHAPE"] > 0.5)


def estimator_config_from_params(values: Mapping[str, float]) -> EstimatorConfig:
    """The estimator a parameter set declares (the EKF2_* ids). PX4 states the process noises
    per sample of the prediction period; the filter takes densities (per sqrt(Hz))."""
    v = checked_params(values)
    period_s = v["EKF2_PREDICT_US"] * 1e-6
    per_sample = math.sqrt(period_s)  # a density is the per-sample sigma times sqrt(period)
    return EstimatorConfig(
        gyro_noise_radps_rthz=v["EKF2_GYR_NOISE"] * per_sample,
        accel_noise_mps2_rthz=v["EKF2_ACC_NOISE"] * per_sample,
        gyro_bias_noise_radps2_rthz=v["EKF2_GYR_B_NOISE"] * per_sample,
        accel_bias_noise_mps3_rthz=v["EKF2_ACC_B_NOISE"] * per_sample,
        gps_pos_noise_m=v["EKF2_GPS_P_NOISE"], gps_vel_noise_mps=v["EKF2_GPS_V_NOISE"],
        baro_noise_m=v["EKF2_BARO_NOISE"], heading_noise_rad=v["EKF2_HEAD_NOISE"],
        gps_pos_gate_sd=v["EKF2_GPS_P_GATE"], gps_vel_gate_sd=v["EKF2_GPS_V_GATE"],
        baro_gate_sd=v["EKF2_BARO_GATE"], heading_gate_sd=v["EKF2_HDG_GATE"],
        predict_period_s=period_s, mag_declination_rad=math.radians(v["EKF2_MAG_DECL"]),
        gravity_mps2=QuadParams().g_mps2)
