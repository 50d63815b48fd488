"""Frames and geodesy: the core's ENU/FLU convention <-> MAVLink's NED/FRD, and local <-> WGS84.

Core (the paper's frame, docs/architecture.md section 3): world ENU (x east, y north, z up), body
FLU (x forward, y left, z up), Euler ZYX (phi roll, theta pitch, psi yaw), R_enu_flu = Rz(psi)
Ry(theta) Rx(phi); psi = 0 points the nose east. MAVLink: world NED, body FRD, quaternions w-first.

Derivation of the attitude map. With T the ENU->NED coordinate swap (x<->y, z flipped) and
T_b = diag(1, -1, -1) the FRD->FLU body map, R_ned_frd = T R_enu_flu T_b. Since
T_b Rx(a) T_b = Rx(a), T_b Ry(a) T_b = Ry(-a), T_b Rz(a) T_b = Rz(-a) and T T_b = Rz(pi/2):

    R_ned_frd = Rz(pi/2 - psi) Ry(-theta) Rx(phi)

so roll_ned = phi (right wing down is positive in both), pitch_ned = -theta (a positive
core pitch tilts the nose down, which tilts the thrust towards +x, eq (13)),
yaw_ned = pi/2 - psi. Body rates follow T_b: (p, q, r)_frd = (p, -q, -r)_flu.
Everything here is pure (numpy, math, pymap3d).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import pymap3d

FloatArray = npt.NDArray[np.float64]

T_ENU_NED: FloatArray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Maps ENU coordinates to NED (and back: it is its own inverse)."""
T_FRD_FLU: FloatArray = np.diag([1.0, -1.0, -1.0])
"""Maps FRD body coordinates to FLU (and back)."""


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi], rad."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


# --- vectors -------------------------------------------------------------------------------

def enu_to_ned(v_enu: npt.ArrayLike) -> FloatArray:
    """(e, n, u) -> (n, e, d) for positions (m) or velocities (m/s); shape (..., 3)."""
    v = np.asarray(v_enu, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v_ned: npt.ArrayLike) -> FloatArray:
    """(n, e, d) -> (e, n, u); the same swap, shape (..., 3)."""
    return enu_to_ned(v_ned)


def yaw_enu_to_ned(psi_enu_rad: float) -> float:
    """Heading: core yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise), rad."""
    return wrap_pi(math.pi / 2.0 - psi_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw -> core yaw, rad, wrapped to (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def body_rates_flu_to_frd(p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates FLU -> FRD, rad/s: (p, -q, -r)."""
    return (p, -q, -r)


def body_rates_frd_to_flu(p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates FRD -> FLU, rad/s: (p, -q, -r)."""
    return (p, -q, -r)


def euler_rates_to_body_rates(phi: float, theta: float, dphi: float, dtheta: float,
                              dpsi: float) -> tuple[float, float, float]:
    """Euler ZYX angle rates (rad/s) -> body rates (p, q, r) in the same body frame
    (docs/architecture.md section 4).

    p = dphi - dpsi s(theta); q = dtheta c(phi) + dpsi s(phi) c(theta);
    r = -dtheta s(phi) + dpsi c(phi) c(theta).
    """
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (dphi - dpsi * sth, dtheta * cph + dpsi * sph * cth, -dtheta * sph + dpsi * cph * cth)


def body_rates_to_euler_rates(phi: float, theta: float, p: float, q: float,
                              r: float) -> tuple[float, float, float]:
    """Inverse of :func:`euler_rates_to_body_rates`, rad/s; singular at theta = +-pi/2."""
    sph, cph = math.sin(phi), math.cos(phi)
    cth = math.cos(theta)
    dpsi = (q * sph + r * cph) / cth
    dtheta = q * cph - r * sph
    dphi = p + dpsi * math.sin(theta)
    return (dphi, dtheta, dpsi)


# --- rotations -----------------------------------------------------------------------------

def rot_zyx(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rz(yaw) Ry(pitch) Rx(roll): body -> world rotation matrix of Euler ZYX angles (rad)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def euler_to_quat(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Euler ZYX (rad) -> unit quaternion (w, x, y, z) of the same rotation, w >= 0."""
    return np.array(euler_to_quat_tuple(roll, pitch, yaw))


def euler_to_quat_tuple(roll: float, pitch: float,
                        yaw: float) -> tuple[float, float, float, float]:
    """:func:`euler_to_quat` as a tuple of floats: plain math rather than numpy on four
    numbers, since the plant calls this every state step."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return (w / n, x / n, y / n, z / n)


def quat_to_euler(q_wxyz: npt.ArrayLike) -> tuple[float, float, float]:
    """Quaternion (w, x, y, z), normalised here -> Euler ZYX (roll, pitch, yaw), rad."""
    w, x, y, z = (float(c) for c in np.asarray(q_wxyz, dtype=np.float64).reshape(4))
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"quaternion {[w, x, y, z]} has no direction")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_to_rot(q_wxyz: npt.ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z) -> rotation matrix."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_enu_to_euler_ned(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Core Euler (phi, theta, psi; ENU/FLU) -> MAVLink Euler (roll, pitch, yaw; NED/FRD), rad."""
    return (phi, -theta, yaw_enu_to_ned(psi))


def euler_ned_to_euler_enu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink Euler (NED/FRD) -> core Euler (ENU/FLU), rad."""
    return (roll, -pitch, yaw_ned_to_enu(yaw))


def euler_enu_to_quat_ned(phi: float, theta: float, psi: float) -> FloatArray:
    """Core attitude (phi, theta, psi; rad) -> q_wxyz of R_ned_frd for MAVLink."""
    return euler_to_quat(*euler_enu_to_euler_ned(phi, theta, psi))


def quat_ned_to_euler_enu(q_wxyz: npt.ArrayLike) -> tuple[float, float, float]:
    """MAVLink attitude q_wxyz (R_ned_frd) -> core (phi, theta, psi), rad."""
    return euler_ned_to_euler_enu(*quat_to_euler(q_wxyz))


# --- geodesy -------------------------------------------------------------------------------

class _HomeFields(NamedTuple):
    lat_deg: float
    lon_deg: float
    alt_m: float


class Home(_HomeFields):
    """The local origin: WGS84 latitude/longitude (deg) and altitude (m), the project's one
    home type (the FC's origin and a mission file's home alike).

    The altitude is used as pymap3d's height; the FC reports the same number as AMSL, and a
    mission file's home altitude is AMSL (the geoid offset is ignored consistently on both
    sides). A tuple (lat, lon, alt) underneath, so it unpacks and compares as the mission
    files' homes always did; immutable, checked at construction.
    """

    __slots__ = ()

    def __new__(cls, lat_deg: float = 47.397742, lon_deg: float = 8.545594,
                alt_m: float = 488.0) -> Home:
        # The default is PX4 SITL's (Zurich), so ground stations open where PX4's do.
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0
                and math.isfinite(alt_m)):
            raise ValueError(f"home ({lat_deg}, {lon_deg}, {alt_m}) is not a place: "
                             "lat in [-90, 90], lon in [-180, 180] deg, finite alt")
        return super().__new__(cls, lat_deg, lon_deg, alt_m)

    @classmethod
    def parse(cls, text: str) -> Home:
        """``"lat,lon,alt"`` (deg, deg, m), as the processes' ``--home`` takes it."""
        parts = text.split(",")
        try:
            lat, lon, alt = (float(v) for v in parts)
        except ValueError:
            raise ValueError(f"home {text!r}: expected lat,lon,alt (deg, deg, m)") from None
        return cls(lat, lon, alt)

    def as_arg(self) -> str:
        """The ``--home`` text of this place (``Home.parse`` reads it back exactly)."""
        return f"{self.lat_deg!r},{self.lon_deg!r},{self.alt_m!r}"


DEFAULT_HOME = Home()
"""The home every process takes when none is given."""


def enu_to_geodetic(e_m: float, n_m: float, u_m: float,
                    home: Home = Home()) -> tuple[float, float, float]:  # noqa: B008 (frozen)
    """Local ENU (m) about ``home`` -> (lat_deg, lon_deg, alt_m) on home's altitude datum."""
    lat, lon, alt = pymap3d.enu2geodetic(e_m, n_m, u_m, home.lat_deg, home.lon_deg, home.alt_m)
    return (float(lat), float(lon), float(alt))


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float,
                    home: Home = Home()) -> tuple[float, float, float]:  # noqa: B008 (frozen)
    """(lat_deg, lon_deg, alt_m) -> local ENU (e, n, u) in m about ``home``."""
    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    return (float(e), float(n), float(u))


# LocalTangentPlane.geo's layout, for compiled code: home, then the map's scale.
GEO_LAT_DEG, GEO_LON_DEG, GEO_ALT_M, GEO_DEG_PER_M_N, GEO_DEG_PER_M_E = range(5)


class LocalTangentPlane:
    """ENU <-> WGS84 near ``home`` by the first-order map pymap3d gives at home.

    For the plant's every-step HIL_STATE_QUATERNION, where pymap3d's full conversion would
    cost more than the physics. Within 1 km of home the horizontal error is below 1 mm and
    the altitude error (earth curvature, e^2 / 2R) below 8 cm; exact conversions (the FC's
    GLOBAL_POSITION_INT, missions) use :func:`enu_to_geodetic`.
    """

    def __init__(self, home: Home = Home()) -> None:  # noqa: B008 (frozen)
        self.home = home
        d = 1.0
        lat_n, _, _ = enu_to_geodetic(0.0, d, 0.0, home)
        _, lon_e, _ = enu_to_geodetic(d, 0.0, 0.0, home)
        self.deg_per_m_north = (lat_n - home.lat_deg) / d
        self.deg_per_m_east = (lon_e - home.lon_deg) / d
        self.geo: FloatArray = np.array([home.lat_deg, home.lon_deg, home.alt_m,
                                         self.deg_per_m_north, self.deg_per_m_east])
        """The map for compiled code (common.hil): home (deg, deg, m), deg per m N and E
        (GEO_*)."""

    def to_geodetic(self, e_m: float, n_m: float, u_m: float) -> tuple[float, float, float]:
        return (self.home.lat_deg + n_m * self.deg_per_m_north,
                self.home.lon_deg + e_m * self.deg_per_m_east, self.home.alt_m + u_m)

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        return ((lon_deg - self.home.lon_deg) / self.deg_per_m_east,
                (lat_deg - self.home.lat_deg) / self.deg_per_m_north, alt_m - self.home.alt_m)
