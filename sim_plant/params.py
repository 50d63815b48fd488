"""The vehicle's physical parameters (paper Table I, as docs/architecture.md section 4 corrects it).

The numeric kernels take parameters as a flat float64 array; the named indices below are the
contract between this dataclass and the kernels (`QuadParams.as_array`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np
import numpy.typing as npt

from common.parameters import SPEC_BY_NAME
from common.state_layout import N_STATE, X_POS, X_PSI

FloatArray = npt.NDArray[np.float64]

# Indices into the parameter array the kernels read.
P_IX, P_IY, P_IZ = 0, 1, 2
P_KFAX, P_KFAY, P_KFAZ = 3, 4, 5
P_KFTX, P_KFTY, P_KFTZ = 6, 7, 8
P_G, P_JR, P_B, P_D, P_M, P_L = 9, 10, 11, 12, 13, 14
P_OMEGA_MAX, P_TAU_MOTOR, P_FRICTION_LITERAL, P_RIGID_BODY = 15, 16, 17, 18
N_PARAMS = 19


@dataclass(frozen=True, slots=True)
class QuadParams:
    """Quadrotor parameters in SI units (Table I of the paper, values as printed).

    ``omega_max_radps`` is ours (the paper gives no rotor limit): 400 rad/s gives a
    thrust-to-weight ratio of about 3. ``tau_motor_s`` > 0 adds a first-order lag from the
    commanded to the actual rotor speed (off, as in the paper). ``friction_literal`` selects the
    paper's printed friction terms (p^2, not sign-preserving) instead of p|p|. ``rigid_body``:
    eqs (10)-(12) read as what they are, Euler's equations for the body rates, instead of
    the paper's Euler-angle accelerations (sim_plant.dynamics says why; SIM_RIGID_BODY).
    """

    ix_kgm2: float = 7.5e-3
    iy_kgm2: float = 7.5e-3
    iz_kgm2: float = 1.3e-3
    kfax: float = 5.567e-4  # rotational friction, N m s^2/rad^2
    kfay: float = 5.567e-4
    kfaz: float = 6.354e-4
    kftx_nspm: float = 5.567e-4  # translational drag, N s/m
    kfty_nspm: float = 5.567e-4
    kftz_nspm: float = 6.354e-4
    g_mps2: float = 9.806
    jr_kgm2: float = 2.8385e-5  # rotor inertia
    b_ns2: float = 2.9842e-5  # thrust coefficient, N s^2/rad^2
    d_nms2: float = 3.232e-6  # drag-torque coefficient, N m s^2/rad^2
    mass_kg: float = 0.65
    arm_m: float = 0.23
    omega_max_radps: float = 400.0
    tau_motor_s: float = 0.0
    friction_literal: bool = False
    rigid_body: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("friction_literal", "rigid_body"):
                continue
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"QuadParams.{f.name} = {v!r}: must be finite and >= 0")
        for name in ("ix_kgm2", "iy_kgm2", "iz_kgm2", "b_ns2", "d_nms2", "mass_kg", "arm_m",
                     "omega_max_radps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"QuadParams.{name} must be > 0")

    @property
    def hover_omega_radps(self) -> float:
        """Rotor speed at which the four rotors together carry the weight: sqrt(m g / 4 b)."""
        return math.sqrt(self.mass_kg * self.g_mps2 / (4.0 * self.b_ns2))

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> QuadParams:
        """A copy with mass and the three inertias multiplied (for robust tuning)."""
        return replace(self, mass_kg=self.mass_kg * mass, ix_kgm2=self.ix_kgm2 * inertia,
                       iy_kgm2=self.iy_kgm2 * inertia, iz_kgm2=self.iz_kgm2 * inertia)

    def as_array(self) -> FloatArray:
        """The flat array the kernels take, laid out by the P_* indices."""
        a = np.empty(N_PARAMS, dtype=np.float64)
        a[P_IX], a[P_IY], a[P_IZ] = self.ix_kgm2, self.iy_kgm2, self.iz_kgm2
        a[P_KFAX], a[P_KFAY], a[P_KFAZ] = self.kfax, self.kfay, self.kfaz
        a[P_KFTX], a[P_KFTY], a[P_KFTZ] = self.kftx_nspm, self.kfty_nspm, self.kftz_nspm
        a[P_G], a[P_JR], a[P_B], a[P_D] = self.g_mps2, self.jr_kgm2, self.b_ns2, self.d_nms2
        a[P_M], a[P_L] = self.mass_kg, self.arm_m
        a[P_OMEGA_MAX], a[P_TAU_MOTOR] = self.omega_max_radps, self.tau_motor_s
        a[P_FRICTION_LITERAL] = 1.0 if self.friction_literal else 0.0
        a[P_RIGID_BODY] = 1.0 if self.rigid_body else 0.0
        return a


PLANT_PARAM_IDS = ("MOT_OMEGA_MAX", "SIM_RIGID_BODY")
"""The vehicle parameters (common.parameters) that describe the plant itself."""


def plant_from_params(values: Mapping[str, float], base: QuadParams = QuadParams()) -> QuadParams:
    """``base`` with what a parameter set declares about the vehicle (``PLANT_PARAM_IDS``).

    The plant's part of ``fc.core.config.configs_from_params``, written here so that the plant
    process (which may import only ``common``) and the FC's model read a parameter set the same
    way. A whole vehicle's set may be passed: the ids the plant does not read are left to the
    FC. A missing id takes its declared default; a value outside its declaration raises
    ValueError naming the id, the value and the allowed range.
    """
    v = {}
    for name in PLANT_PARAM_IDS:
        spec = SPEC_BY_NAME[name]
        v[name] = float(values.get(name, spec.default))
        problem = spec.check(v[name])
        if problem is not None:
            raise ValueError(problem)
    return replace(base, omega_max_radps=v["MOT_OMEGA_MAX"],
                   rigid_body=v["SIM_RIGID_BODY"] > 0.5)


# Disturbance model array: kind, six amplitudes (SI units of each acceleration), frequency,
# then the wind velocity (m/s, ENU) the drag of eqs (13)-(15) acts against, which the caller
# writes at every step (sim_plant.wind).
DIST_OFF, DIST_SINE, DIST_CONST = 0, 1, 2
D_KIND, D_AMP0, D_FREQ, D_T0 = 0, 1, 7, 8
D_WIND = 9  # 3: wind velocity (m/s, ENU)
N_DIST = 12
D_AMPS = slice(D_AMP0, D_AMP0 + 6)  # the six amplitudes
D_WIND_ENU = slice(D_WIND, D_WIND + 3)

DISTURBANCE_CODES: dict[str, int] = {"off": DIST_OFF, "paper": DIST_SINE, "constant": DIST_CONST}
"""``Disturbance.kind`` -> the array's D_KIND code (paper: the sine the paper flies)."""
DISTURBANCE_KINDS: tuple[str, ...] = tuple(DISTURBANCE_CODES)
"""The names ``Disturbance.kind`` (and every ``--disturbance`` option) takes."""
DISTURBANCE_KINDS_TEXT = f"{', '.join(DISTURBANCE_KINDS[:-1])} or {DISTURBANCE_KINDS[-1]}"
"""The same as a sentence's list, for the messages that name them."""


@dataclass(frozen=True, slots=True)
class Disturbance:
    """Additive disturbances d1..d6 on the six accelerations (typo 7 of docs/architecture.md
    section 4).

    kind "paper": d_i = A_i sin(omega (t + t0)) with omega = 0.5 rad/s; "constant":
    d_i = A_i; "off". Amplitudes in rad/s^2 (roll, pitch, yaw) and m/s^2 (x, y, z); the
    paper gives none, the default is 1 on every axis. ``t0_s`` shifts the phase, so an
    offline run can replay the disturbance a SITL flight met (its plant clock had run t0
    before the scenario began). ``wind_enu_mps``: a steady wind (m/s, ENU); the drag of eqs
    (13)-(15) acts on the velocity relative to the air, -K_ft (v - w). A turbulent wind is
    written into the array's ``D_WIND`` slots at every step by the caller.
    """

    kind: str = "off"
    amplitude: tuple[float, float, float, float, float, float] = (1.0,) * 6
    freq_radps: float = 0.5
    t0_s: float = 0.0
    wind_enu_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCE_KINDS:
            raise ValueError(f"disturbance kind {self.kind!r}: expected {DISTURBANCE_KINDS_TEXT}")
        if len(self.amplitude) != 6 or not all(math.isfinite(a) for a in self.amplitude):
            raise ValueError("disturbance amplitude: expected six finite numbers")
        if not (math.isfinite(self.freq_radps) and math.isfinite(self.t0_s)):
            raise ValueError("disturbance frequency and time offset must be finite")
        if len(self.wind_enu_mps) != 3 or not all(math.isfinite(w) for w in self.wind_enu_mps):
            raise ValueError(f"disturbance wind_enu_mps {self.wind_enu_mps!r}: expected three "
                             "finite numbers (m/s, ENU)")

    def scaled(self, factor: float) -> Disturbance:
        return replace(self, amplitude=tuple(a * factor for a in self.amplitude))  # type: ignore[arg-type]

    def as_array(self) -> FloatArray:
        a = np.zeros(N_DIST, dtype=np.float64)
        a[D_KIND] = DISTURBANCE_CODES[self.kind]
        a[D_AMPS] = self.amplitude
        a[D_FREQ] = self.freq_radps
        a[D_T0] = self.t0_s
        a[D_WIND_ENU] = self.wind_enu_mps
        return a

# The state layout (X_*, N_STATE) is common.state_layout's.


def initial_state(pos_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  yaw_rad: float = 0.0) -> FloatArray:
    """A vehicle at rest at ``pos_enu_m`` with yaw ``yaw_rad`` and rotors stopped."""
    x = np.zeros(N_STATE, dtype=np.float64)
    x[X_POS] = pos_enu_m
    x[X_PSI] = yaw_rad
    return x
