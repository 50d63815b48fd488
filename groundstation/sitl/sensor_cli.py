"""The sensor, estimator and controller options of `quad-sitl up|fly`."""

from __future__ import annotations

import argparse
from typing import Any

from fc.core.controllers import CONTROLLERS


def add_arguments(ap: argparse.ArgumentParser, sensors: str, estimator: str) -> None:
    """The plant's sensors and the FC's estimator, passed to every vehicle, and the
    controller it flies."""
    ap.add_argument("--controller", choices=tuple(CONTROLLERS),
                    help="fly this controller (sets CTRL_TYPE over the gain file's)")
    ap.add_argument("--sensors", default=sensors, metavar="PROFILE",
                    help="sensor profile of the plants: ideal, px4-gazebo, consumer or a "
                         f"JSON/TOML file (default {sensors})")
    ap.add_argument("--sensor-seed", type=int, default=0,
                    help="seed of the sensor noise; vehicle i gets SEED + i - 1")
    ap.add_argument("--estimator", default=estimator, choices=("truth", "ekf"),
                    help="what the FCs fly on: their EKF's estimate from the sensors, or the "
                         f"plant's true state (the paper's idealised loop); default {estimator}")
    ap.add_argument("--wind", default=None, metavar="E,N,U",
                    help="mean wind, m/s ENU (default none)")
    ap.add_argument("--turbulence", default="off",
                    help="Dryden turbulence: off, light, moderate or severe")


def sitl_options(a: argparse.Namespace) -> dict[str, Any]:
    """The Sitl keyword arguments of :func:`add_arguments`' options."""
    extra = ["--turbulence", a.turbulence]
    if a.wind:
        extra += ["--wind", a.wind]
    return {"sensors": a.sensors, "estimator": a.estimator, "sensor_seed": a.sensor_seed,
            "plant_args": extra}


def pick_estimator(a: argparse.Namespace) -> str | None:
    """`fly` as `up`: simulated sensors (--sensors other than ideal) without --estimator fly
    on the EKF, not on the true state the sensors would then go unused by; the note saying
    so, or None (the estimator as given or as defaulted)."""
    given = getattr(a, "given", ())  # the options the command line gave (launcher.main)
    if "estimator" in given or a.sensors == "ideal" or a.estimator == "ekf":
        return None
    a.estimator = "ekf"
    return (f"--sensors {a.sensors} without --estimator: flying on the EKF's estimate, as "
            "`quad-sitl up` does (--estimator truth flies on the true state)")
