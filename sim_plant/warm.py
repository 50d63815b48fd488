"""Compile and cache the plant's kernels (run by ``python -m groundstation.warm`` at install):
what the plant process runs first, with the ideal and the px4-gazebo sensors."""

from __future__ import annotations

import sys

from common.airframe import QuadParams
from common.frames import DEFAULT_HOME
from sim_plant.params import Disturbance
from sim_plant.plant import Plant
from sim_plant.sensor_profile import load_profile


def main() -> int:
    for sensors in ("ideal", "px4-gazebo"):
        Plant(QuadParams(), Disturbance(), 1000.0, 500.0, DEFAULT_HOME,
              sensors=load_profile(sensors, 500.0)).warm_up()
    return 0


if __name__ == "__main__":
    sys.exit(main())
