"""The command-line options of every `quad-tune` command that flies the model offline, and the
configuration they give: a parameter set (a `.parm`) through ``fc.core.config`` as the FC reads
it, with the options given on the command line overriding the set's values; and what the
controller flies on (``--sensors``, ``--estimator``: groundstation.tuning.sim ``Sensing``)."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

from common.airframe import QuadParams
from common.parameters import SPEC_BY_NAME, SwitchingMode
from fc.core.config import SWITCHING_MODES, VehicleConfig, configs_from_params
from fc.core.controllers import CONTROLLERS
from groundstation.tuning.sim import ALIGN_S, ESTIMATORS, Sensing
from missions.scenarios import LOOP_NAMES, PAPER_LOOP_PATH, Loop, read_airframe
from sim_plant.params import DISTURBANCE_KINDS
from sim_plant.wind import LEVELS, WindProfile

OVERRIDES = (
    ("controller", "--controller", "CTRL_TYPE"),
    ("rate_hz", "--rate-hz", "CTRL_RATE_HZ"),
    ("omega_max", "--omega-max", "MOT_OMEGA_MAX"),
    ("switching", "--switching", "SMC_SW_MODE"),
    ("bl_phi", "--bl-phi", "SMC_BL_PHI"),
    ("adaptive", "--adaptive", "SMC_ADAPT"),
)
"""(argparse dest, option, parameter id): the options that override a parameter set."""

_GAIN_IDS = frozenset(p for spec in CONTROLLERS.values() for p in spec.param_names)
"""Every controller's gain ids: the gains, not "other parameters" of a set."""


def add_model_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that flies the model offline."""
    p.add_argument("--scenario", default="hover",
                   help="hover, circle_land, or a mission file (.plan/.waypoints)")
    p.add_argument("--disturbance", default="off", choices=DISTURBANCE_KINDS)
    p.add_argument("--loop", default=Loop.PAPER.value, choices=LOOP_NAMES,
                   help="paper: the paper's loop as printed (missions/params/paper-loop.parm "
                        "over the gain file; its tables); envelope: the declared defaults, "
                        "the tilt and thrust limits a vehicle flies in every mode")
    g = p.add_argument_group(
        "overrides", "Each of these replaces one parameter of the gain file (or the declared "
        "default); what was overridden is printed.")
    g.add_argument("--controller", choices=tuple(CONTROLLERS),
                   help="controller (CTRL_TYPE: " + ", ".join(
                       f"{s.ctrl_type} {n}" for n, s in CONTROLLERS.items()) + "); it flies "
                        "its own gains (fc.core.controllers), from the file or the defaults")
    g.add_argument("--rate-hz", type=float, help="control rate, Hz (CTRL_RATE_HZ)")
    g.add_argument("--omega-max", type=float, help="rotor limit, rad/s (MOT_OMEGA_MAX)")
    g.add_argument("--switching", choices=SWITCHING_MODES,
                   help="switching function (SMC_SW_MODE " + ", ".join(
                       f"{int(m)} {m.name.lower()}" for m in SwitchingMode) + ")")
    g.add_argument("--bl-phi", type=float, help="boundary-layer width (SMC_BL_PHI)")
    g.add_argument("--adaptive", action=argparse.BooleanOptionalAction,
                   help="adaptive k, paper III.B (SMC_ADAPT 1; --no-adaptive: 0)")
    p.add_argument("--airframe", metavar="FILE.parm",
                   help="the vehicle flown and modelled (missions/airframes/; default the "
                        "paper's quadrotor): its ids replace the gain file's")
    p.add_argument("--motor-tau", type=float, default=None,
                   help="plant motor lag, s; 0 = none (default: the airframe's AF_MOT_TAU; "
                        "the plant's only, the controller's model has none)")
    s = p.add_argument_group(
        "sensors", "What the controller flies on. By default the paper's idealised "
        "loop: ideal sensors and the true state.")
    s.add_argument("--sensors", default="ideal", metavar="PROFILE",
                   help="sensor profile: ideal, px4-gazebo, consumer, or a JSON/TOML file "
                        "(sim_plant.sensor_profile)")
    s.add_argument("--estimator", default="truth", choices=ESTIMATORS,
                   help="ekf: fly the FC's EKF on the sensors (its EKF2_* parameters from "
                        "the gain file); truth: the true state (default)")
    s.add_argument("--sensor-seed", type=int, default=0,
                   help="seed of the sensor noise and turbulence; candidate i of a batch "
                        "draws stream i (candidate 0 = a plant with --sensor-seed S)")
    s.add_argument("--align-s", type=float, default=None,
                   help=f"ground time, rotors off, before the scenario starts (default "
                        f"{ALIGN_S:g} s with --estimator ekf, the EKF's alignment; else 0)")
    s.add_argument("--wind", default=None, metavar="E,N,U", help="mean wind, m/s ENU")
    s.add_argument("--turbulence", default="off",
                   help="Dryden turbulence: " + ", ".join(LEVELS) + " or sigma_w (m/s)")


def overrides(args: argparse.Namespace) -> dict[str, float]:
    """The parameter values the command line sets (parameter id -> value)."""
    out: dict[str, float] = {}
    for dest, _option, name in OVERRIDES:
        value = getattr(args, dest, None)
        if value is None:
            continue
        if dest == "controller":
            value = CONTROLLERS[value].ctrl_type
        elif dest == "switching":
            value = SwitchingMode[value.upper()]
        elif dest == "adaptive":
            value = 1.0 if value else 0.0
        out[name] = float(value)
    return out


@dataclass(frozen=True)
class ModelSetup:
    """What an offline flight uses: the vehicle's configuration, the plant flown (the
    configuration's with the plant-only options), and where each non-default value came from."""

    vehicle: VehicleConfig
    plant: QuadParams
    sources: dict[str, str]
    sensing: Sensing | None = None
    """On sensors (None: the paper's idealised loop)."""

    def describe(self) -> str:
        """``ID value (source)`` for each value that is not its declared default."""
        loop = sorted({src for src in self.sources.values() if src.startswith("--loop")})
        parts = [f"{name} {self.vehicle.values[name]:g} ({src})"
                 for name, src in self.sources.items() if not src.startswith("--loop")]
        parts += [f"the paper's loop ({src}, {PAPER_LOOP_PATH.name})" for src in loop]
        if self.plant.tau_motor_s != self.vehicle.plant.tau_motor_s:
            parts.append(f"motor lag {self.plant.tau_motor_s:g} s (--motor-tau)")
        sn = self.sensing
        if sn is not None:
            parts.append(f"sensors {sn.profile}, estimator {sn.estimator}, seed {sn.seed}, "
                         f"{sn.ground_s:g} s on the ground first"
                         + (f", wind {sn.wind.mean_enu_mps} m/s turbulence {sn.wind.turbulence}"
                            if sn.wind != WindProfile() else ""))
        return ", ".join(parts) or "declared defaults"


def model_setup(args: argparse.Namespace, params: Mapping[str, float],
                origin: str = "file") -> ModelSetup:
    """``params`` (a `.parm` file's) with the command line's overrides, through the one
    mapping the FC uses; ``origin`` names where ``params`` came from in the description."""
    over = overrides(args)
    option_of = {name: option for _dest, option, name in OVERRIDES}
    loop = Loop(args.loop).overlay()
    airframe_path = getattr(args, "airframe", None)
    airframe = read_airframe(airframe_path) if airframe_path else {}
    params = {**params, **airframe, **loop}
    vc = configs_from_params({**params, **over})
    sources: dict[str, str] = {}
    for name, value in vc.values.items():
        if name in over:
            sources[name] = option_of[name]
        elif name in airframe:
            if value != float(SPEC_BY_NAME[name].default):
                sources[name] = "--airframe"
        elif name in loop:
            sources[name] = f"--loop {args.loop}"
        elif name in params and value != float(SPEC_BY_NAME[name].default) and \
                name not in _GAIN_IDS:
            sources[name] = origin
    motor_tau = getattr(args, "motor_tau", None)
    plant = vc.plant if motor_tau is None else dataclasses.replace(vc.plant,
                                                                   tau_motor_s=motor_tau)
    return ModelSetup(vc, plant, sources, sensing_from_args(args, vc.values))


def sensing_from_args(args: argparse.Namespace, values: Mapping[str, float]) -> Sensing | None:
    """The ``--sensors`` group's Sensing (the estimator configured by ``values``, as the FC
    reads its EKF2_* parameters); None for the paper's idealised loop. ValueError naming the
    option for a bad value."""
    estimator = getattr(args, "estimator", "truth")
    align = getattr(args, "align_s", None)
    wind_text = getattr(args, "wind", None)
    try:
        mean = tuple(float(v) for v in wind_text.split(",")) if wind_text else (0.0, 0.0, 0.0)
    except ValueError:
        raise ValueError(f"--wind {wind_text!r}: expected E,N,U in m/s") from None
    turb_text = getattr(args, "turbulence", "off")
    try:
        turb: str | float = turb_text if turb_text in LEVELS else float(turb_text)
    except ValueError:
        raise ValueError(f"--turbulence {turb_text!r}: expected one of {', '.join(LEVELS)} "
                         "or sigma_w in m/s") from None
    sensing = Sensing.from_params(
        values, profile=getattr(args, "sensors", "ideal"), estimator=estimator,
        seed=getattr(args, "sensor_seed", 0), align_s=align,
        wind=WindProfile(mean, turb))  # type: ignore[arg-type]
    return None if sensing.idealised else sensing
