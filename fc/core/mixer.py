"""Mixer: rotor speeds from (U1, U2, U3, U4), eq (16) inverted (docs/architecture.md section 5).

Two ways to meet the rotor limits [0, omega_max], by CA_DESAT (``MIX_*``):

- ``MIX_CLIP``, the paper's: each rotor's w^2 clipped on its own. When one clips, the torques
  the others make are no longer the ones asked for: at a low collective a large roll demand
  stops one rotor and turns into pitch and yaw as well.
- ``MIX_DESATURATE``, PX4's sequential desaturation with airmode off
  (``ControlAllocationSequentialDesaturation::mixAirmodeDisabled``, PX4-Autopilot
  src/modules/control_allocator): thrust, roll and pitch mixed; the collective lowered (never
  raised) to fit, then the roll and the pitch torque scaled down as far as needed; yaw added
  last and scaled to fit; the collective lowered once more. The torque axes keep their
  directions, the least important part gives way first.

The mix works on w^2, in which eq (16) is linear: U1 = b sum w^2, U2 = b (w4^2 - w2^2),
U3 = b (w3^2 - w1^2), U4 = d (w1^2 - w2^2 + w3^2 - w4^2) (the arm l is in U2, U3's gains).
:func:`mix` is that closed form (the paper's + layout); :func:`mix_general` any other
geometry, through the airframe's allocation matrix (common.airframe.allocation_matrix): the
rotors' w^2 = A (U1/b, U2/b, U3/b, U4/d), with the same two ways to meet the limits.
"""

from __future__ import annotations

import math

from common.jit import inline_kernel
from common.parameters import MixerMode

MIX_CLIP, MIX_DESATURATE = int(MixerMode.CLIP), int(MixerMode.DESATURATE)


@inline_kernel
def _desat_gain(s0, s1, s2, s3, v0, v1, v2, v3, hi):  # type: ignore[no-untyped-def]
    """PX4's computeDesaturationGain: the multiple k of (v0..v3) that, added to (s0..s3),
    brings the worst entries below 0 and above ``hi`` back to the bounds (k_min + k_max)."""
    k_min = 0.0
    k_max = 0.0
    for s, v in ((s0, v0), (s1, v1), (s2, v2), (s3, v3)):
        if abs(v) < 1e-12:
            continue
        k = 0.0
        if s < 0.0:
            k = -s / v
        elif s > hi:
            k = (hi - s) / v
        else:
            continue
        k_min = min(k_min, k)
        k_max = max(k_max, k)
    return k_min + k_max


@inline_kernel
def _desaturate(s0, s1, s2, s3, v0, v1, v2, v3, hi, lo_gain, hi_gain):  # type: ignore[no-untyped-def]
    """(s0..s3) moved along (v0..v3) by the desaturation gain, clamped to [lo_gain,
    hi_gain], then by half the gain left (PX4's desaturateActuators)."""
    for half in (1.0, 0.5):
        k = half * _desat_gain(s0, s1, s2, s3, v0, v1, v2, v3, hi)
        k = min(max(k, lo_gain), hi_gain)
        s0, s1, s2, s3 = s0 + k * v0, s1 + k * v1, s2 + k * v2, s3 + k * v3
    return s0, s1, s2, s3


@inline_kernel
def _mix_desaturated(base, roll, pitch, yaw, wmax2):  # type: ignore[no-untyped-def]
    """w^2 of the four rotors by PX4's airmode-off sequence (module docstring)."""
    s0, s1, s2, s3 = base - pitch, base - roll, base + pitch, base + roll
    big = math.inf
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, 1.0, 1.0, 1.0, 1.0, wmax2, -big, 0.0)
    # Roll then pitch scaled by at most their whole demand (gain in [-1, 0]).
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, 0.0, -roll, 0.0, roll, wmax2, -1.0, 0.0)
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, -pitch, 0.0, pitch, 0.0, wmax2, -1.0, 0.0)
    s0, s1, s2, s3 = s0 + yaw, s1 - yaw, s2 + yaw, s3 - yaw
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, yaw, -yaw, yaw, -yaw, wmax2, -1.0, 0.0)
    return _desaturate(s0, s1, s2, s3, 1.0, 1.0, 1.0, 1.0, wmax2, -big, 0.0)


@inline_kernel
def _write_speeds(sq0, sq1, sq2, sq3, wmax2, out, at):  # type: ignore[no-untyped-def]
    """The rotor speeds of the four w^2 into out[at:at + 4], each clipped to [0, wmax2];
    True if one was."""
    clipped = False
    for i, sq in enumerate((sq0, sq1, sq2, sq3)):
        if sq < 0.0:
            sq = 0.0
            clipped = True
        elif sq > wmax2:
            sq = wmax2
            clipped = True
        out[at + i] = math.sqrt(sq)
    return clipped


@inline_kernel
def mix(u1, u2, u3, u4, b, d, omega_max, out, at=0, mode=MIX_CLIP):  # type: ignore[no-untyped-def]
    """Write the four rotor speeds (rad/s) into ``out[at:at + 4]``; True if the demand did
    not fit the rotor limits (clipped, or desaturated).

    w1^2 = U1/4b - U3/2b + U4/4d, w2^2 = U1/4b - U2/2b - U4/4d,
    w3^2 = U1/4b + U3/2b + U4/4d, w4^2 = U1/4b + U2/2b - U4/4d, fitted to
    [0, omega_max^2] as ``mode`` says (MIX_CLIP: each clipped)."""
    base = u1 / (4.0 * b)
    pitch = u3 / (2.0 * b)
    roll = u2 / (2.0 * b)
    yaw = u4 / (4.0 * d)
    wmax2 = omega_max * omega_max
    sq0 = base - pitch + yaw
    sq1 = base - roll - yaw
    sq2 = base + pitch + yaw
    sq3 = base + roll - yaw
    clipped = False
    if mode == MIX_DESATURATE:
        if min(sq0, sq1, sq2, sq3) < 0.0 or max(sq0, sq1, sq2, sq3) > wmax2:
            clipped = True
            sq0, sq1, sq2, sq3 = _mix_desaturated(base, roll, pitch, yaw, wmax2)
    return _write_speeds(sq0, sq1, sq2, sq3, wmax2, out, at) or clipped


@inline_kernel
def _general_desaturated(t0, t1, t2, t3, r0, r1, r2, r3, p0, p1, p2, p3, y0, y1, y2, y3,  # type: ignore[no-untyped-def]
                         a, at, wmax2):
    """w^2 of the four rotors by PX4's airmode-off sequence for any geometry: thrust (t),
    roll (r), pitch (p) and yaw (y) parts of each rotor's w^2; the collective moves along
    the allocation's thrust column ``a[at + 4 i]``."""
    big = math.inf
    c0, c1, c2, c3 = a[at], a[at + 4], a[at + 8], a[at + 12]
    cmax = max(abs(c0), abs(c1), abs(c2), abs(c3))
    c0, c1, c2, c3 = c0 / cmax, c1 / cmax, c2 / cmax, c3 / cmax
    s0, s1, s2, s3 = t0 + r0 + p0, t1 + r1 + p1, t2 + r2 + p2, t3 + r3 + p3
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, c0, c1, c2, c3, wmax2, -big, 0.0)
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, r0, r1, r2, r3, wmax2, -1.0, 0.0)
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, p0, p1, p2, p3, wmax2, -1.0, 0.0)
    s0, s1, s2, s3 = s0 + y0, s1 + y1, s2 + y2, s3 + y3
    s0, s1, s2, s3 = _desaturate(s0, s1, s2, s3, y0, y1, y2, y3, wmax2, -1.0, 0.0)
    return _desaturate(s0, s1, s2, s3, c0, c1, c2, c3, wmax2, -big, 0.0)


@inline_kernel
def mix_general(u1, u2, u3, u4, b, d, omega_max, a, at, out, out_at=0, mode=MIX_CLIP):  # type: ignore[no-untyped-def]
    """:func:`mix` for any rotor geometry: ``a[at:at + 16]`` is the allocation matrix, row
    by rotor, columns (U1/b, U2/b, U3/b, U4/d) (module docstring). Writes the four rotor
    speeds (rad/s) into ``out[out_at:out_at + 4]``; True if the demand did not fit."""
    n1, n2, n3, n4 = u1 / b, u2 / b, u3 / b, u4 / d
    t0, t1, t2, t3 = a[at] * n1, a[at + 4] * n1, a[at + 8] * n1, a[at + 12] * n1
    r0, r1, r2, r3 = a[at + 1] * n2, a[at + 5] * n2, a[at + 9] * n2, a[at + 13] * n2
    p0, p1, p2, p3 = a[at + 2] * n3, a[at + 6] * n3, a[at + 10] * n3, a[at + 14] * n3
    y0, y1, y2, y3 = a[at + 3] * n4, a[at + 7] * n4, a[at + 11] * n4, a[at + 15] * n4
    wmax2 = omega_max * omega_max
    sq0, sq1, sq2, sq3 = t0 + r0 + p0 + y0, t1 + r1 + p1 + y1, t2 + r2 + p2 + y2, \
        t3 + r3 + p3 + y3
    clipped = False
    if mode == MIX_DESATURATE:
        if min(sq0, sq1, sq2, sq3) < 0.0 or max(sq0, sq1, sq2, sq3) > wmax2:
            clipped = True
            sq0, sq1, sq2, sq3 = _general_desaturated(t0, t1, t2, t3, r0, r1, r2, r3, p0, p1,
                                                      p2, p3, y0, y1, y2, y3, a, at, wmax2)
    return _write_speeds(sq0, sq1, sq2, sq3, wmax2, out, out_at) or clipped
