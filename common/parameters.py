"""Every tunable of the flight controller, declared once: name, default, bounds, unit, meaning.

The FC's live registry, the MAVLink parameter protocol, `.parm` gain files and the tuner all
read these declarations; nothing else may restate a bound or a unit.

Ids are MAVLink parameter ids (at most 16 characters, upper case). Every value travels as
MAV_PARAM_TYPE_REAL32; integer-valued ones say so with ``integer=True`` and are checked for it.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

AXES: tuple[str, ...] = ("ROLL", "PITCH", "YAW", "X", "Y", "Z")
"""The six controlled outputs, in the paper's order (phi, theta, psi, x, y, z)."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: its id, default, inclusive bounds, unit and a one-line description."""

    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str
    integer: bool = False
    choices: tuple[tuple[int, str], ...] = ()
    """An enumerated parameter's (value, name) pairs, from its enum (below); only these
    values are accepted."""

    def __post_init__(self) -> None:
        if not (1 <= len(self.name) <= 16) or self.name != self.name.upper():
            raise ValueError(f"parameter id {self.name!r} must be 1..16 upper-case characters")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"{self.name}: default {self.default} outside "
                             f"[{self.min}, {self.max}]")
        if self.choices and not (self.integer and int(self.default) in self.choice_values):
            raise ValueError(f"{self.name}: an enumerated parameter is an integer whose "
                             "default is one of its choices")

    @property
    def choice_values(self) -> tuple[int, ...]:
        return tuple(v for v, _ in self.choices)

    def check(self, value: float) -> str | None:
        """Return None if ``value`` is acceptable, else a message saying why and what is allowed."""
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return f"{self.name}: {value!r} is not a number"
        if not math.isfinite(value):
            return f"{self.name}: {value} is not finite; allowed range [{self.min:g}, {self.max:g}]"
        if value < self.min or value > self.max:
            return (f"{self.name}: {value:g} out of range; allowed range "
                    f"[{self.min:g}, {self.max:g}] {self.unit}".rstrip())
        if self.integer and value != int(value):
            return f"{self.name}: {value:g} must be an integer in [{self.min:g}, {self.max:g}]"
        if self.choices and int(value) not in self.choice_values:
            return f"{self.name}: {value:g} is not one of {_choice_text(self.choices)}"
        return None


def _choice_text(choices: tuple[tuple[int, str], ...]) -> str:
    return ", ".join(f"{v} {name.lower()}" for v, name in choices)


def _choice(name: str, default: int, what: str, values: type[enum.IntEnum]) -> ParamSpec:
    """An enumerated integer parameter whose choices are the members of ``values``; its
    description lists them, so they are written once, in the enum."""
    choices = tuple((int(m), m.name) for m in values)
    return ParamSpec(name, default, min(v for v, _ in choices), max(v for v, _ in choices), "",
                     f"{what}: {_choice_text(choices)}", integer=True, choices=choices)


class CtrlType(enum.IntEnum):
    """CTRL_TYPE: the controller the FC flies (fc.core.controllers)."""

    SMC = 0
    PID = 1
    STA = 2
    ISMC = 3


class SwitchingMode(enum.IntEnum):
    """SMC_SW_MODE: the switching function of the sliding-mode laws."""

    SIGN = 0
    SAT = 1
    TANH = 2


class AttError(enum.IntEnum):
    """SMC_ATT_ERR: how the attitude loop measures its error."""

    EULER = 0  # the Euler-angle differences of eq 31: the paper's, singular at 90 deg pitch
    QUATERNION = 1  # the rotation from the desired attitude, in the body axes: any attitude


class MixerMode(enum.IntEnum):
    """CA_DESAT: how the mixer meets the rotor limits (fc.core.mixer)."""

    CLIP = 0  # each rotor clipped on its own: the paper's eq 16 inverted
    DESATURATE = 1  # PX4's sequential desaturation, airmode off


class NavDllAct(enum.IntEnum):
    """NAV_DLL_ACT: what a lost GCS link does (PX4's values)."""

    NONE = 0
    HOLD = 1
    LAND = 2
    RTL = 3
    DISARM = 4


class GfAction(enum.IntEnum):
    """GF_ACTION: what a geofence breach does (PX4's values; 4, terminate, is not flown)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 5


FLIGHTTERM_OFF_KEY = 121212
"""CBRK_FLIGHTTERM's key, as PX4's circuit breakers have it: this value switches flight
termination off (the default); any other value switches it on."""


# The paper's quadrotor (Table I; docs/architecture.md section 4): the default airframe.
# Its rotors in PX4's terms (FRD body frame, CA_ROTORn_*): eq 16's + layout, rotor 1 ahead,
# 2 right, 3 behind, 4 left, at the arm l; KM = yaw moment / thrust, positive for a rotor
# whose reaction torque turns the body clockwise seen from above (+z in FRD), as PX4 has it.
# |KM| is Table I's d / b, written so that b * |KM| is d to the last bit.
PAPER_ARM_M = 0.23
PAPER_KM = 0.10830373299376718  # 3.232e-6 / 2.9842e-5
PAPER_ROTOR_PX_M = (PAPER_ARM_M, 0.0, -PAPER_ARM_M, 0.0)
PAPER_ROTOR_PY_M = (0.0, PAPER_ARM_M, 0.0, -PAPER_ARM_M)
PAPER_ROTOR_KM = (-PAPER_KM, PAPER_KM, -PAPER_KM, PAPER_KM)
ROTOR_COUNT = 4
"""Rotors of every airframe: the state holds four rotor speeds (common.state_layout)."""


def _airframe_specs() -> list[ParamSpec]:
    """The airframe (common.airframe): mass, inertia, rotors and drag, read alike by the
    plant, the FC's model and the tuner."""
    specs = [
        ParamSpec("CA_ROTOR_COUNT", ROTOR_COUNT, ROTOR_COUNT, ROTOR_COUNT, "",
                  "rotors (quadrotors only: four)", integer=True)]
    for i in range(ROTOR_COUNT):
        specs += [
            ParamSpec(f"CA_ROTOR{i}_PX", PAPER_ROTOR_PX_M[i], -5.0, 5.0, "m",
                      f"rotor {i}: position ahead of the centre of mass (FRD x)"),
            ParamSpec(f"CA_ROTOR{i}_PY", PAPER_ROTOR_PY_M[i], -5.0, 5.0, "m",
                      f"rotor {i}: position right of the centre of mass (FRD y)"),
            ParamSpec(f"CA_ROTOR{i}_KM", PAPER_ROTOR_KM[i], -1.0, 1.0, "m",
                      f"rotor {i}: yaw moment per thrust; > 0 turns the body clockwise seen "
                      "from above (PX4's sign)")]
    specs += [
        ParamSpec("AF_MASS", 0.65, 0.01, 100.0, "kg", "airframe: mass"),
        ParamSpec("AF_IXX", 7.5e-3, 1e-6, 10.0, "kg m^2", "airframe: roll inertia"),
        ParamSpec("AF_IYY", 7.5e-3, 1e-6, 10.0, "kg m^2", "airframe: pitch inertia"),
        ParamSpec("AF_IZZ", 1.3e-3, 1e-6, 10.0, "kg m^2", "airframe: yaw inertia"),
        ParamSpec("AF_CT", 2.9842e-5, 1e-9, 1e-2, "N s^2/rad^2",
                  "airframe: rotor thrust coefficient b, thrust = b omega^2"),
        ParamSpec("AF_JR", 2.8385e-5, 0.0, 1e-2, "kg m^2",
                  "airframe: rotor inertia (gyroscopic term of eqs 10-11)"),
        ParamSpec("AF_MOT_TAU", 0.0, 0.0, 0.5, "s",
                  "airframe: motor time constant, commanded to actual rotor speed; 0 = none"),
    ]
    for axis, kfa, kft in (("X", 5.567e-4, 5.567e-4), ("Y", 5.567e-4, 5.567e-4),
                           ("Z", 6.354e-4, 6.354e-4)):
        specs += [
            ParamSpec(f"AF_KFA_{axis}", kfa, 0.0, 1.0, "N m s^2/rad^2",
                      f"airframe: rotational friction about body {axis.lower()} (eqs 10-12)"),
            ParamSpec(f"AF_KFT_{axis}", kft, 0.0, 10.0, "N s/m",
                      f"airframe: translational drag along {axis.lower()} (eqs 13-15)")]
    return specs


# Table II of the paper, PSO column: the shipped defaults.
PAPER_PSO_LAMBDA = (67.50988, 42.66285, 42.07678, 2.85765, 2.43910, 3.09832)
PAPER_PSO_K = (0.54350, 0.00001, 5.33146, 0.00001, 0.00001, 0.33234)
PAPER_CS_LAMBDA = (218.712, 108.118, 30.254, 13.932, 3.378, 2.867)
PAPER_CS_K = (5.476, 13.679, 2.708, 0.294, 0.541, 0.078)

GAIN_MAX = 1000.0
"""Upper bound on every SMC gain; wide enough for any tuner's search space."""

_ANGLE_AXES = {"ROLL", "PITCH", "YAW"}


def _gain_specs() -> list[ParamSpec]:
    specs: list[ParamSpec] = []
    for axis, lam in zip(AXES, PAPER_PSO_LAMBDA, strict=True):
        specs.append(ParamSpec(f"SMC_LAM_{axis}", lam, 0.0, GAIN_MAX, "1/s",
                               f"SMC sliding-surface slope lambda for {axis.lower()} (eq 33)"))
    for axis, k in zip(AXES, PAPER_PSO_K, strict=True):
        unit = "rad/s^2" if axis in _ANGLE_AXES else "m/s^2"
        specs.append(ParamSpec(f"SMC_K_{axis}", k, 0.0, GAIN_MAX, unit,
                               f"SMC switching gain k for {axis.lower()} (eq 38)"))
    return specs


def _axis_specs(prefix: str, values: tuple[float, ...], units: tuple[str, str], what: str,
                bound: float = GAIN_MAX) -> list[ParamSpec]:
    """Six per-axis gains ``<prefix>_<AXIS>``; ``units``: (angle axes, position axes)."""
    return [ParamSpec(f"{prefix}_{axis}", v, 0.0, bound,
                      units[0] if axis in _ANGLE_AXES else units[1], f"{what} for {axis.lower()}")
            for axis, v in zip(AXES, values, strict=True)]


# The other controllers of CTRL_TYPE (fc.core.controllers): hand-picked defaults that hold
# hover with and without the paper's disturbance (missions/gains/<name>.parm ship them).
PID_KP = (1200.0, 1200.0, 1200.0, 12.0, 12.0, 12.0)
PID_KI = (8000.0, 8000.0, 8000.0, 8.0, 8.0, 8.0)
PID_KD = (60.0, 60.0, 60.0, 6.0, 6.0, 6.0)
STA_K1 = (0.1, 0.1, 0.1, 1.5, 1.5, 1.5)
STA_K2 = (0.2, 0.2, 0.2, 2.0, 2.0, 2.0)
ISMC_K = (1.5, 1.5, 1.5, 1.5, 1.5, 1.5)
ISMC_PHI = (0.2, 0.2, 0.2, 0.2, 0.2, 0.2)


def _controller_specs() -> list[ParamSpec]:
    return [
        _choice("CTRL_TYPE", 0,
                "controller (smc: the paper's SMC, pid: cascaded PID, sta: super-twisting, "
                "ismc: integral SMC)", CtrlType),
        *_axis_specs("PID_KP", PID_KP, ("1/s^2", "1/s^2"), "PID proportional gain kp",
                     1e5),
        *_axis_specs("PID_KI", PID_KI, ("1/s^3", "1/s^3"), "PID integral gain ki", 1e6),
        *_axis_specs("PID_KD", PID_KD, ("1/s", "1/s"), "PID derivative gain kd"),
        *_axis_specs("STA_LAM", PAPER_PSO_LAMBDA, ("1/s", "1/s"),
                     "super-twisting sliding-surface slope lambda"),
        *_axis_specs("STA_K1", STA_K1, ("rad^0.5/s^1.5", "m^0.5/s^1.5"),
                     "super-twisting gain k1 on |s|^(1/2) sign(s)"),
        *_axis_specs("STA_K2", STA_K2, ("rad/s^3", "m/s^3"),
                     "super-twisting integral gain k2 on sign(s)"),
        *_axis_specs("ISMC_LAM", PAPER_PSO_LAMBDA, ("1/s", "1/s"),
                     "integral SMC nominal-loop slope lambda"),
        *_axis_specs("ISMC_K", ISMC_K, ("rad/s^2", "m/s^2"),
                     "integral SMC switching gain k"),
        *_axis_specs("ISMC_PHI", ISMC_PHI, ("rad/s", "m/s"),
                     "integral SMC boundary layer phi of sat(s/phi); 0 = sign(s)", 100.0),
    ]


GAIN_NAMES: tuple[str, ...] = tuple(s.name for s in _gain_specs())
"""The twelve gain ids in kernel order: lambda_1..6 then k_1..6 (roll, pitch, yaw, x, y, z)."""

PARAMS: tuple[ParamSpec, ...] = (
    *_gain_specs(),
    *_controller_specs(),
    _choice("SMC_SW_MODE", 0, "switching function (sat and tanh of s/phi)", SwitchingMode),
    _choice("SMC_ATT_ERR", 1, "attitude error of the attitude surfaces (the paper's eq 31 on "
            "Euler angles, or the body-axis rotation from the desired attitude)", AttError),
    ParamSpec("SMC_BL_PHI", 0.05, 1e-6, 100.0, "",
              "boundary-layer width phi for sat/tanh switching"),
    ParamSpec("SMC_ADAPT", 0, 0, 1, "", "adaptive switching gain (paper III.B, safe discrete form)",
              integer=True),
    ParamSpec("SMC_AD_GAMMA", 0.5, 0.0, 1000.0, "1/s", "adaptation rate gamma of k"),
    ParamSpec("SMC_AD_EPS", 0.02, 0.0, 10.0, "", "adaptation dead zone on |s|"),
    ParamSpec("SMC_AD_SIGMA", 0.02, 0.0, 100.0, "1/s",
              "adaptation leakage sigma towards the tuned k"),
    ParamSpec("SMC_AD_KMAX", 3.0, 0.0, GAIN_MAX, "", "upper bound of the adapted k"),
    ParamSpec("MPC_TILTMAX_AIR", 45.0, 0.0, 89.0, "deg",
              "tilt limit of the commanded thrust vector in every mode (vertical thrust "
              "first, within MPC_THR_MIN..MPC_THR_MAX); 0 = off, the paper's loop"),
    ParamSpec("MPC_THR_MIN", 0.12, 0.0, 0.4, "",
              "least collective thrust the position modes ask for, normalised"),
    ParamSpec("MPC_THR_MAX", 1.0, 0.5, 1.0, "",
              "most collective thrust the position modes ask for, normalised"),
    ParamSpec("MPC_XY_VEL_MAX", 12.0, 0.1, 20.0, "m/s", "shaped setpoints: horizontal speed"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, 0.1, 8.0, "m/s", "shaped setpoints: climb speed"),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, 0.1, 4.0, "m/s", "shaped setpoints: descent speed"),
    ParamSpec("MPC_ACC_HOR", 3.0, 0.1, 15.0, "m/s^2", "shaped setpoints: horizontal acceleration"),
    ParamSpec("MPC_ACC_UP_MAX", 4.0, 0.1, 15.0, "m/s^2", "shaped setpoints: upward acceleration"),
    ParamSpec("MPC_ACC_DOWN_MAX", 3.0, 0.1, 15.0, "m/s^2",
              "shaped setpoints: downward acceleration"),
    ParamSpec("MPC_JERK_AUTO", 4.0, 0.1, 80.0, "m/s^3", "shaped setpoints: jerk"),
    ParamSpec("MPC_YAWRAUTO_MAX", 45.0, 1.0, 360.0, "deg/s", "shaped setpoints: yaw rate"),
    ParamSpec("MPC_THR_HOVER", 0.5, 0.1, 0.8, "",
              "normalised thrust that holds the weight (full thrust is the weight over it)"),
    ParamSpec("OFB_SHAPE", 1, 0, 1, "",
              "offboard targets: 1 shaped within the MPC_* limits, 0 raw steps (the paper's "
              "hover step)", integer=True),
    _choice("CA_DESAT", 1, "mixer at the rotor limits (clip each rotor, the paper's; or "
            "PX4's desaturation: collective lowered, then roll, pitch and yaw scaled)",
            MixerMode),
    ParamSpec("MC_ROLLRATE_MAX", 720.0, 0.0, 1800.0, "deg/s",
              "most roll rate the attitude loop asks for (SMC_ATT_ERR quaternion); 0 = none"),
    ParamSpec("MC_PITCHRATE_MAX", 720.0, 0.0, 1800.0, "deg/s",
              "most pitch rate the attitude loop asks for (SMC_ATT_ERR quaternion); 0 = none"),
    ParamSpec("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s",
              "most yaw rate the attitude loop asks for (SMC_ATT_ERR quaternion); 0 = none"),
    ParamSpec("SIM_RIGID_BODY", 1, 0, 1, "",
              "simulated vehicle (read by the plant at start): 1 eqs 10-12 as the rigid "
              "body's rate equations, valid at any attitude; 0 the paper's model, eqs 10-12 "
              "as Euler-angle accelerations, a crash past 90 deg of tilt", integer=True),
    ParamSpec("CTRL_RATE_HZ", 500, 50, 2000, "Hz", "controller update rate", integer=True),
    ParamSpec("MOT_OMEGA_MAX", 400.0, 50.0, 2000.0, "rad/s",
              "rotor speed that a normalised command of 1.0 means"),
    *_airframe_specs(),
    ParamSpec("NAV_TKO_SPD", 2.0 / 3.0, 0.05, 5.0, "m/s",
              "climb speed of a take-off (NAV_TRAJ 0: the mean, 1: the peak)"),
    ParamSpec("NAV_LND_SPD", 0.5, 0.05, 3.0, "m/s",
              "descent speed of a landing (NAV_TRAJ 0: the mean, 1: the peak)"),
    ParamSpec("NAV_CRUISE_SPD", 1.0, 0.05, 15.0, "m/s", "mean horizontal speed between items"),
    ParamSpec("NAV_SETTLE_S", 1.0, 0.0, 30.0, "s", "hold after take-off before the next item"),
    ParamSpec("NAV_ACC_RAD", 10.0, 0.01, 20.0, "m",
              "acceptance radius of a waypoint: NAV_TRAJ 1 passes within it, cornering at "
              "sqrt(MPC_XY_TRAJ_P MPC_ACC_HOR r tan(alpha/2)) (PX4's default 10: 3.9 m/s at "
              "90 deg); unused by NAV_TRAJ 0"),
    ParamSpec("NAV_TRAJ", 1, 0, 1, "",
              "mission trajectories: 1 waypoints at speed (MPC_XY_CRUISE peak, corners slowed "
              "by angle and NAV_ACC_RAD, within the MPC_* limits, from the reference's "
              "velocity), 0 a timed minimum-jerk leg at NAV_CRUISE_SPD mean speed stopping at "
              "each item (the paper's loop)", integer=True),
    ParamSpec("MPC_XY_CRUISE", 5.0, 0.1, 20.0, "m/s",
              "NAV_TRAJ 1: horizontal peak speed of a mission leg (DO_CHANGE_SPEED overrides; "
              "at most MPC_XY_VEL_MAX)"),
    ParamSpec("MPC_XY_TRAJ_P", 0.5, 0.0, 1.0, "",
              "NAV_TRAJ 1: share of the acceleration a corner's speed is computed from (PX4's "
              "sqrt(P a r tan(alpha/2)))"),
    ParamSpec("MIS_TAKEOFF_ALT", 2.0, 0.2, 100.0, "m", "take-off altitude when none is given"),
    ParamSpec("COM_DISARM_LAND", 1.0, 0.0, 20.0, "s",
              "landed this long before auto-disarm; 0 = off"),
    ParamSpec("COM_PLNT_LOSS_T", 0.5, 0.05, 10.0, "s", "no plant state this long: plant link lost"),
    ParamSpec("COM_STALE_T", 0.1, 0.01, 10.0, "s",
              "real time, armed: no plant state this long: state stale, blind descent, land"),
    ParamSpec("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "no GCS heartbeat this long: GCS link lost"),
    _choice("NAV_DLL_ACT", 0, "GCS link loss action", NavDllAct),
    ParamSpec("COM_OF_LOSS_T", 1.0, 0.1, 60.0, "s", "no offboard setpoint this long: hold"),
    ParamSpec("RTL_RETURN_ALT", 2.0, 0.2, 100.0, "m", "altitude of the return leg of RTL"),
    _choice("GF_ACTION", 0, "geofence breach action (PX4's values; 4, terminate, is not flown)",
            GfAction),
    ParamSpec("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "geofence radius about home; 0 = off"),
    ParamSpec("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "geofence ceiling above home; 0 = off"),
    ParamSpec("EKF2_EN", 0, 0, 1, "",
              "fly on: 1 the EKF's estimate from the sensors, 0 the plant's true state (the "
              "paper's idealised loop; quad-sitl up sets 1); taken at the next arm",
              integer=True),
    # The EKF (fc.core.estimator), with PX4 EKF2's names, units and meanings: the process
    # noises per sample of the EKF2_PREDICT_US prediction period, as PX4 states them.
    ParamSpec("EKF2_GYR_NOISE", 0.015, 1e-4, 1.0, "rad/s", "EKF: gyro noise"),
    ParamSpec("EKF2_ACC_NOISE", 0.35, 1e-3, 10.0, "m/s^2", "EKF: accelerometer noise"),
    ParamSpec("EKF2_GYR_B_NOISE", 0.001, 1e-6, 1.0, "rad/s^2", "EKF: gyro bias random walk"),
    ParamSpec("EKF2_ACC_B_NOISE", 0.2, 1e-6, 1.0, "m/s^3",
              "EKF: accelerometer bias random walk"),
    ParamSpec("EKF2_GPS_P_NOISE", 0.5, 0.01, 10.0, "m", "EKF: GPS position noise floor"),
    ParamSpec("EKF2_GPS_V_NOISE", 0.3, 0.01, 5.0, "m/s", "EKF: GPS velocity noise floor"),
    ParamSpec("EKF2_BARO_NOISE", 3.5, 0.01, 15.0, "m", "EKF: barometer height noise"),
    ParamSpec("EKF2_HEAD_NOISE", 0.3, 0.01, 1.0, "rad", "EKF: magnetic heading noise"),
    ParamSpec("EKF2_GPS_P_GATE", 5.0, 1.0, 100.0, "SD", "EKF: GPS position innovation gate"),
    ParamSpec("EKF2_GPS_V_GATE", 5.0, 1.0, 100.0, "SD", "EKF: GPS velocity innovation gate"),
    ParamSpec("EKF2_BARO_GATE", 5.0, 1.0, 100.0, "SD", "EKF: barometer innovation gate"),
    ParamSpec("EKF2_HDG_GATE", 2.6, 1.0, 100.0, "SD", "EKF: heading innovation gate"),
    ParamSpec("EKF2_PREDICT_US", 10000, 1000, 20000, "us",
              "EKF: covariance prediction period", integer=True),
    ParamSpec("EKF2_MAG_DECL", 3.0, -180.0, 180.0, "deg",
              "EKF: magnetic declination at home, east positive (the sensor profiles' field)"),
    ParamSpec("COM_POS_FS_DELAY", 1.0, 0.1, 100.0, "s",
              "EKF, armed: no GPS fused this long: position lost, land on dead reckoning"),
    ParamSpec("COM_IMU_LOSS_T", 0.05, 0.005, 5.0, "s",
              "EKF, armed: no IMU sample this long (sim): attitude lost, blind descent"),
    ParamSpec("FD_FAIL_R", 60, 0, 180, "deg",
              "attitude failure: |roll| past this, armed: disarm on take-off, in flight warn "
              "(or terminate, CBRK_FLIGHTTERM); 0 = off", integer=True),
    ParamSpec("FD_FAIL_P", 60, 0, 180, "deg",
              "attitude failure: |pitch| past this, armed: disarm on take-off, in flight warn "
              "(or terminate, CBRK_FLIGHTTERM); 0 = off", integer=True),
    ParamSpec("FD_FAIL_R_TTRI", 0.3, 0.02, 5.0, "s", "roll past FD_FAIL_R this long: failure"),
    ParamSpec("FD_FAIL_P_TTRI", 0.3, 0.02, 5.0, "s", "pitch past FD_FAIL_P this long: failure"),
    ParamSpec("COM_SPOOLUP_TIME", 1.0, 0.0, 30.0, "s",
              "motor spool-up after arming; the take-off window of the attitude failure "
              "detector ends this + 3 s after the arm"),
    # The arming checks (fc.vehicle.arming), PX4's COM_ARM_* where PX4 has one.
    ParamSpec("COM_ARM_EKF_VEL", 0.5, 0.0, 1.0, "",
              "arming: EKF velocity innovation test ratio (low-passed) at most this; 0 = off"),
    ParamSpec("COM_ARM_EKF_POS", 0.5, 0.0, 1.0, "",
              "arming: EKF horizontal position innovation test ratio at most this; 0 = off"),
    ParamSpec("COM_ARM_EKF_HGT", 1.0, 0.0, 1.0, "",
              "arming: EKF height innovation test ratio at most this; 0 = off"),
    ParamSpec("COM_ARM_EKF_YAW", 0.5, 0.0, 1.0, "",
              "arming: EKF heading innovation test ratio at most this; 0 = off"),
    ParamSpec("COM_ARM_MIS_REQ", 0, 0, 1, "",
              "arming: 1 a valid mission is required (always in mission mode)", integer=True),
    ParamSpec("COM_ARM_SDCARD", 1, 0, 2, "",
              "arming with the on-board log not writable: 0 allowed, 1 warn, 2 refused",
              integer=True),
    ParamSpec("COM_ARM_CRASH", 1, 0, 1, "",
              "arming after a crash: 1 refused until a reboot or a force arm, 0 allowed "
              "(no PX4 counterpart)", integer=True),
    ParamSpec("CBRK_FLIGHTTERM", FLIGHTTERM_OFF_KEY, 0, FLIGHTTERM_OFF_KEY, "",
              f"circuit breaker: {FLIGHTTERM_OFF_KEY} flight termination off (an attitude "
              "failure in flight warns), any other value on (it stops the motors)",
              integer=True),
)

SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in PARAMS}


def defaults() -> dict[str, float]:
    """A fresh mapping of every parameter id to its default value."""
    return {s.name: float(s.default) for s in PARAMS}


def check_value(name: str, value: float) -> None:
    """Raise ValueError naming the id, the value and the allowed range unless ``name`` is a
    declared parameter and ``value`` acceptable for it."""
    spec = SPEC_BY_NAME.get(name)
    if spec is None:
        raise ValueError(f"unknown parameter {name!r} (ids are declared in "
                         "common/parameters.py)")
    problem = spec.check(value)
    if problem is not None:
        raise ValueError(problem)

