"""The plant's own arrays: the disturbance model and the initial state.

The airframe (QuadParams, its P_* layout and its reading from parameters) is common's
(common.airframe), since the FC's model reads it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from common.state_layout import N_STATE, X_POS, X_PSI

FloatArray = npt.NDArray[np.float64]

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
