"""The airframe: the vehicle's physical parameters, read alike by the plant, the FC's model and
the tuner (docs/architecture.md section 4 corrects Table I's equations).

Declared once, as parameters (common.parameters: CA_ROTORn_*, AF_*, MOT_OMEGA_MAX,
SIM_RIGID_BODY); :func:`airframe_from_params` reads a parameter set into a
:class:`QuadParams`, and :meth:`QuadParams.as_array` lays it out for the numeric kernels by
the P_* indices below. The default is the paper's quadrotor; `missions/airframes/` holds
others as `.parm` files.

Rotors are given as PX4 gives them: positions in the FRD body frame and KM, the yaw moment
per thrust. The controllers' inputs stay the paper's (U1..U4, eq 16, in its FLU-like body
frame): U1 the collective thrust, U2 and U3 the roll and pitch torques over the arm l, U4
the yaw torque. With rotor i at (px, py) FRD making thrust T_i = b w_i^2, FLU torques are
roll -py T, pitch -px T, yaw -KM T (PX4's ActuatorEffectivenessRotors with the thrust
along -z FRD, turned into FLU). So, per unit b w^2, rotor i adds -py/l to U2/b, -px/l to
U3/b and -KM/|KM|max to U4/d with d = b |KM|max: the rows P_ROT_EX, P_ROT_EY, P_ROT_EZ.
The paper's layout (``LAYOUT_PLUS``) keeps eq 16's closed form, to the last bit; any other
geometry (``LAYOUT_GENERAL``) goes through those rows, and the FC inverts them
(:func:`allocation_matrix`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np
import numpy.typing as npt

from common.parameters import (
    PAPER_ROTOR_KM,
    PAPER_ROTOR_PX_M,
    PAPER_ROTOR_PY_M,
    ROTOR_COUNT,
    SPEC_BY_NAME,
)

FloatArray = npt.NDArray[np.float64]
Quad = tuple[float, float, float, float]

# Indices into the parameter array the kernels read.
P_IX, P_IY, P_IZ = 0, 1, 2
P_KFAX, P_KFAY, P_KFAZ = 3, 4, 5
P_KFTX, P_KFTY, P_KFTZ = 6, 7, 8
P_G, P_JR, P_B, P_D, P_M, P_L = 9, 10, 11, 12, 13, 14
P_OMEGA_MAX, P_TAU_MOTOR, P_FRICTION_LITERAL, P_RIGID_BODY = 15, 16, 17, 18
P_LAYOUT = 19  # LAYOUT_PLUS or LAYOUT_GENERAL
P_ROT_EX = 20  # 4: each rotor's share of U2 / b per w^2 (-py / l)
P_ROT_EY = 24  # 4: of U3 / b (-px / l)
P_ROT_EZ = 28  # 4: of U4 / d (-KM / |KM|max); its sign is the rotor's spin (eqs 10-11)
N_PARAMS = 32

LAYOUT_PLUS, LAYOUT_GENERAL = 0, 1
"""P_LAYOUT: eq 16's + quadrotor (its closed form), or any geometry (the effectiveness rows)."""


@dataclass(frozen=True, slots=True)
class QuadParams:
    """Quadrotor parameters in SI units (Table I of the paper, values as printed, by default).

    ``omega_max_radps`` is ours (the paper gives no rotor limit): 400 rad/s gives a
    thrust-to-weight ratio of about 3. ``tau_motor_s`` > 0 adds a first-order lag from the
    commanded to the actual rotor speed (off, as in the paper). ``friction_literal`` selects the
    paper's printed friction terms (p^2, not sign-preserving) instead of p|p|. ``rigid_body``:
    eqs (10)-(12) read as what they are, Euler's equations for the body rates, instead of
    the paper's Euler-angle accelerations (sim_plant.dynamics says why; SIM_RIGID_BODY).
    ``rotor_px_m``, ``rotor_py_m``, ``rotor_km``: the rotors as PX4 gives them (module
    docstring); the arm l and the yaw coefficient d follow from them.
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
    mass_kg: float = 0.65
    omega_max_radps: float = 400.0
    tau_motor_s: float = 0.0
    friction_literal: bool = False
    rigid_body: bool = False
    rotor_px_m: Quad = PAPER_ROTOR_PX_M
    rotor_py_m: Quad = PAPER_ROTOR_PY_M
    rotor_km: Quad = PAPER_ROTOR_KM

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("friction_literal", "rigid_body"):
                continue
            if f.name.startswith("rotor_"):
                if len(v) != ROTOR_COUNT or not all(math.isfinite(c) for c in v):
                    raise ValueError(f"QuadParams.{f.name} = {v!r}: expected {ROTOR_COUNT} "
                                     "finite numbers")
                continue
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"QuadParams.{f.name} = {v!r}: must be finite and >= 0")
        for name in ("ix_kgm2", "iy_kgm2", "iz_kgm2", "b_ns2", "mass_kg", "omega_max_radps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"QuadParams.{name} must be > 0")
        problem = geometry_problem(self.rotor_px_m, self.rotor_py_m, self.rotor_km)
        if problem is not None:
            raise ValueError(problem)

    @property
    def is_plus(self) -> bool:
        """The paper's + layout (eq 16): rotors ahead, right, behind, left at one arm, spinning
        in turn; its closed form is flown."""
        l, k = self.rotor_px_m[0], self.rotor_km[1]
        return (l > 0 and k > 0 and self.rotor_px_m == (l, 0.0, -l, 0.0)
                and self.rotor_py_m == (0.0, l, 0.0, -l) and self.rotor_km == (-k, k, -k, k))

    @property
    def arm_m(self) -> float:
        """The arm l that U2 and U3 are torques over: the + layout's, else the largest
        distance of a rotor from a body axis."""
        return max(max(abs(v) for v in self.rotor_px_m), max(abs(v) for v in self.rotor_py_m))

    @property
    def km_max(self) -> float:
        return max(abs(v) for v in self.rotor_km)

    @property
    def d_nms2(self) -> float:
        """Yaw-moment coefficient d (eq 16), N m s^2/rad^2: b |KM|max."""
        return self.b_ns2 * self.km_max

    @property
    def hover_omega_radps(self) -> float:
        """Rotor speed at which the four rotors together carry the weight: sqrt(m g / 4 b)."""
        return math.sqrt(self.mass_kg * self.g_mps2 / (ROTOR_COUNT * self.b_ns2))

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> QuadParams:
        """A copy with mass and the three inertias multiplied (for robust tuning)."""
        return replace(self, mass_kg=self.mass_kg * mass, ix_kgm2=self.ix_kgm2 * inertia,
                       iy_kgm2=self.iy_kgm2 * inertia, iz_kgm2=self.iz_kgm2 * inertia)

    def effectiveness(self) -> FloatArray:
        """The 4 x 4 map from the rotors' w^2 to (U1/b, U2/b, U3/b, U4/d) (module docstring)."""
        l, k = self.arm_m, self.km_max
        return np.array([[1.0] * ROTOR_COUNT,
                         [-py / l for py in self.rotor_py_m],
                         [-px / l for px in self.rotor_px_m],
                         [-km / k for km in self.rotor_km]])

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
        a[P_LAYOUT] = LAYOUT_PLUS if self.is_plus else LAYOUT_GENERAL
        e = self.effectiveness()
        a[P_ROT_EX:P_ROT_EX + ROTOR_COUNT] = e[1]
        a[P_ROT_EY:P_ROT_EY + ROTOR_COUNT] = e[2]
        a[P_ROT_EZ:P_ROT_EZ + ROTOR_COUNT] = e[3]
        return a


def geometry_problem(px: Quad, py: Quad, km: Quad) -> str | None:
    """Why rotors at ``px``, ``py`` (m, FRD) with moments ``km`` cannot fly a quadrotor
    (no roll, pitch or yaw torque, or torques that are not independent), naming the
    parameters; None if they can."""
    ids = "CA_ROTOR0..3"
    for values, suffix, torque in ((py, "PY", "roll"), (px, "PX", "pitch"), (km, "KM", "yaw")):
        if max(abs(v) for v in values) < 1e-6:
            return f"{ids}_{suffix}: all zero, the rotors make no {torque} torque"
    l = max(max(abs(v) for v in px), max(abs(v) for v in py))
    k = max(abs(v) for v in km)
    e = np.array([[1.0] * ROTOR_COUNT, [-v / l for v in py], [-v / l for v in px],
                  [-v / k for v in km]])
    if np.linalg.cond(e) > 1e6:
        return (f"{ids}_PX, _PY, _KM: the rotors' thrust and roll, pitch and yaw torques are "
                "not independent (the allocation cannot be inverted)")
    return None


def allocation_matrix(p: QuadParams) -> FloatArray:
    """The 4 x 4 map from (U1/b, U2/b, U3/b, U4/d) to the rotors' w^2: the effectiveness
    inverted (four rotors, four inputs: exactly)."""
    return np.asarray(np.linalg.inv(p.effectiveness()), dtype=np.float64)


AIRFRAME_PARAM_IDS: tuple[str, ...] = tuple(
    name for name in SPEC_BY_NAME if name.startswith(("CA_ROTOR", "AF_"))) + (
    "MOT_OMEGA_MAX", "SIM_RIGID_BODY")
"""The parameters (common.parameters) that describe the vehicle itself."""


def _checked(values: Mapping[str, float]) -> dict[str, float]:
    v = {}
    for name in AIRFRAME_PARAM_IDS:
        spec = SPEC_BY_NAME[name]
        v[name] = float(values.get(name, spec.default))
        problem = spec.check(v[name])
        if problem is not None:
            raise ValueError(problem)
    return v


def _rotors(v: Mapping[str, float], suffix: str) -> Quad:
    a, b, c, d = (v[f"CA_ROTOR{i}_{suffix}"] for i in range(ROTOR_COUNT))
    return (a, b, c, d)


def airframe_from_params(values: Mapping[str, float],
                         base: QuadParams = QuadParams()) -> QuadParams:
    """``base`` with what a parameter set declares about the vehicle (``AIRFRAME_PARAM_IDS``).

    The one reading of an airframe: the plant process, the FC's model and the tuner call it
    on the same parameter set. A whole vehicle's set may be passed: the ids the airframe does
    not read are ignored. A missing id takes its declared default; a value outside its
    declaration, or a geometry that cannot fly, raises ValueError naming the id."""
    v = _checked(values)
    return replace(
        base, mass_kg=v["AF_MASS"], ix_kgm2=v["AF_IXX"], iy_kgm2=v["AF_IYY"],
        iz_kgm2=v["AF_IZZ"], b_ns2=v["AF_CT"], jr_kgm2=v["AF_JR"], tau_motor_s=v["AF_MOT_TAU"],
        kfax=v["AF_KFA_X"], kfay=v["AF_KFA_Y"], kfaz=v["AF_KFA_Z"], kftx_nspm=v["AF_KFT_X"],
        kfty_nspm=v["AF_KFT_Y"], kftz_nspm=v["AF_KFT_Z"], omega_max_radps=v["MOT_OMEGA_MAX"],
        rigid_body=v["SIM_RIGID_BODY"] > 0.5, rotor_px_m=_rotors(v, "PX"),
        rotor_py_m=_rotors(v, "PY"), rotor_km=_rotors(v, "KM"))

