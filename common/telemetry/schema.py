"""Telemetry keys and schemas (docs/architecture.md section 10): what travels, under which key, in
which encoding. No zenoh here.

- Keys: ``uav/<sysid>/<suffix>``, suffixes in :data:`STREAMS` (published), ``status``,
  ``gains`` and :data:`PLAN` (queryables, JSON), ``alive`` (liveliness token). The
  per-tick streams travel by default together, one :class:`Tick` sample per control tick
  on ``telem/tick`` (with a seq that makes losses visible), or each on its own key (FC
  ``--telem-layout streams``); a subscriber hands out the same per-stream samples either way.
- Payloads: msgspec MessagePack, positional (``array_like``) for the high-rate streams; the
  schema name and version travel in the encoding (``application/msgpack;Attitude/1``), a
  receiver skips (and counts) a schema it does not know. Every sample carries the FC tick
  (1 = the first control tick, the tlog's first record), the sim time ``t_us`` and the
  wall-clock publish time ``pub_ns`` (time.time_ns, for one-way latency on one machine).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgspec

ROOT = "uav"
SCHEMA_ENCODING = "application/msgpack;{name}/{version}"
MAVLINK_ENCODING = "application/mavlink;MavlinkFrame/2"
JSON_ENCODING = "application/json"


class TelemetryConfigError(ValueError):
    """Zenoh settings that cannot be used (bad endpoint, mode); the message says which."""


class Header(msgspec.Struct, array_like=True, frozen=True):
    """Common first fields: FC tick (1-based), sim time (us), publish wall time (ns)."""

    tick: int
    t_us: int
    pub_ns: int


class Attitude(Header, frozen=True):
    """Euler ZYX attitude (world ENU) and Euler angle rates (state x[0:3], x[6:9])."""

    phi_rad: float
    theta_rad: float
    psi_rad: float
    dphi_radps: float
    dtheta_radps: float
    dpsi_radps: float


class Position(Header, frozen=True):
    """Position and velocity, world ENU (state x[3:6], x[9:12])."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float


class Reference(Header, frozen=True):
    """The reference the controller tracked (fc.core.control R_* layout), world ENU."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    ax_mps2: float
    ay_mps2: float
    az_mps2: float
    yaw_rad: float
    yaw_rate_radps: float
    yaw_acc_radps2: float


class SmcError(Header, frozen=True):
    """Tracking errors e = X - X_d (eq 31): roll, pitch, yaw (rad), x, y, z (m)."""

    e_phi_rad: float
    e_theta_rad: float
    e_psi_rad: float
    e_x_m: float
    e_y_m: float
    e_z_m: float


class SmcSurface(Header, frozen=True):
    """Sliding surfaces s = de + lambda e (eq 32), same axis order as SmcError."""

    s_phi: float
    s_theta: float
    s_psi: float
    s_x: float
    s_y: float
    s_z: float


class SmcTerms(Header, frozen=True):
    """Equivalent and switching parts (U2, U3, U4, Ux, Uy, Uz), U1..U4 demanded (N, N m),
    desired roll and pitch (rad), 1 if the mixer clipped a rotor."""

    ueq_u2: float
    ueq_u3: float
    ueq_u4: float
    ueq_ux: float
    ueq_uy: float
    ueq_uz: float
    usw_u2: float
    usw_u3: float
    usw_u4: float
    usw_ux: float
    usw_uy: float
    usw_uz: float
    u1_n: float
    u2_nm: float
    u3_nm: float
    u4_nm: float
    phi_d_rad: float
    theta_d_rad: float
    saturated: float


class RotorCmd(Header, frozen=True):
    """Rotor speeds: what the mixer asked before the clip (signed sqrt of the demanded
    omega^2, rad/s) and what was sent after the clip to [0, omega_max] (rad/s)."""

    cmd1_radps: float
    cmd2_radps: float
    cmd3_radps: float
    cmd4_radps: float
    omega1_radps: float
    omega2_radps: float
    omega3_radps: float
    omega4_radps: float


class ModeState(Header, frozen=True):
    """Armed flag and PX4 main/sub mode (docs/architecture.md section 9)."""

    armed: bool
    main_mode: int
    sub_mode: int


class MissionProgress(Header, frozen=True):
    """Current mission item and the number of items (published on change; the last value
    is also answered to a query on the same key, for late joiners)."""

    current_seq: int
    count: int


class Text(Header, frozen=True):
    """A STATUSTEXT the FC sent (MAV_SEVERITY, text)."""

    severity: int
    text: str


class Tick(msgspec.Struct, array_like=True, frozen=True):
    """Every per-tick stream of one control tick in one sample (``uav/<sysid>/telem/tick``,
    the FC's default layout): one put and one delivery per tick instead of one per stream.
    After the header, ``seq`` counts the vehicle's tick samples (1, 2, ... from the FC's
    start; a gap is a sample lost on the way), then the fields of each stream after its
    header, in :data:`TICK_STREAMS` order; nil for a stream decimated away on this tick."""

    tick: int
    t_us: int
    pub_ns: int
    seq: int
    attitude: tuple[float, ...] | None
    position: tuple[float, ...] | None
    reference: tuple[float, ...] | None
    smc_error: tuple[float, ...] | None
    smc_surface: tuple[float, ...] | None
    smc_terms: tuple[float, ...] | None
    rotor_cmd: tuple[float, ...] | None
    mode: tuple[bool, int, int] | None


SCHEMA_VERSION = 1
PLAN = "mission/plan"  # queryable (JSON): home, mission, fence, GF_MAX_* (fc.telemetry)


@dataclass(frozen=True)
class Stream:
    """One published stream: its name (for options and files), key suffix and schema."""

    name: str
    suffix: str
    schema: type[msgspec.Struct] | None  # None: raw MAVLink frames

    @property
    def encoding(self) -> str:
        if self.schema is None:
            return MAVLINK_ENCODING
        return SCHEMA_ENCODING.format(name=self.schema.__name__, version=SCHEMA_VERSION)


STREAMS: dict[str, Stream] = {s.name: s for s in (
    Stream("attitude", "telem/attitude", Attitude),
    Stream("position", "telem/position", Position),
    Stream("reference", "ctrl/reference", Reference),
    Stream("smc_error", "ctrl/smc/error", SmcError),
    Stream("smc_surface", "ctrl/smc/surface", SmcSurface),
    Stream("smc_terms", "ctrl/smc/terms", SmcTerms),
    Stream("rotor_cmd", "ctrl/rotor_cmd", RotorCmd),
    Stream("mode", "state/mode", ModeState),
    Stream("mission_progress", "mission/progress", MissionProgress),
    Stream("text", "event/text", Text),
    Stream("mavlink_out", "mavlink/out", None),
)}
TICK_STREAMS = ("attitude", "position", "reference", "smc_error", "smc_surface", "smc_terms",
                "rotor_cmd", "mode")  # one sample per (decimated) control tick
# The carrier of the "tick" layout: not a stream of its own, its content is split back into
# the per-tick streams above on reception (consumers see the same samples either way).
TICK = Stream("tick", "telem/tick", Tick)
LAYOUTS = ("tick", "streams", "both")  # FC --telem-layout: one sample per tick, per stream
BY_SUFFIX = {s.suffix: s for s in (*STREAMS.values(), TICK)}
DECODERS = {s.name: msgspec.msgpack.Decoder(s.schema)
             for s in (*STREAMS.values(), TICK) if s.schema}
TICK_SCHEMAS = tuple((name, STREAMS[name].schema) for name in TICK_STREAMS)


def key(sysid: int | str, suffix: str) -> str:
    """``uav/<sysid>/<suffix>``; sysid ``*`` for every vehicle."""
    return f"{ROOT}/{sysid}/{suffix}"


def parse_key(k: str) -> tuple[int, str] | None:
    """(sysid, suffix) of a ``uav/<sysid>/...`` key, None for anything else."""
    parts = k.split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT or not parts[1].isdigit():
        return None
    return int(parts[1]), parts[2]


def schema_fields(stream: str) -> tuple[str, ...]:
    """Field names of a stream's schema, in wire order (empty for raw frames)."""
    schema = STREAMS[stream].schema
    return tuple(schema.__struct_fields__) if schema else ()


def encode(values: list[Any] | tuple[Any, ...]) -> bytes:
    """A positional sample (the fields of a schema in order) as MessagePack: the same bytes
    as ``msgspec.msgpack.encode`` of the array_like struct, without building it."""
    return msgspec.msgpack.encode(values)


def encode_json(doc: Any) -> bytes:
    """``doc`` as JSON; a NaN or infinity as null (msgspec's JSON has no other spelling for
    them: an unset field of a mission item or a fence reads as null)."""
    return msgspec.json.encode(doc)


def split_tick(t: Tick) -> dict[str, Any]:
    """The per-tick streams a tick sample carries: {stream: schema struct}. Raises TypeError
    for a body of the wrong length."""
    out: dict[str, Any] = {}
    for name, schema in TICK_SCHEMAS:
        body = getattr(t, name)
        if body is not None:
            assert schema is not None
            out[name] = schema(t.tick, t.t_us, t.pub_ns, *body)
    return out


def decode(stream: str, raw: bytes) -> Any:
    """Decode one stored payload of a stream (schema struct; bytes for raw frames)."""
    schema = STREAMS[stream].schema
    return raw if schema is None else DECODERS[stream].decode(raw)


def schema_types(stream: str) -> list[tuple[str, type]]:
    """(field, Python type) of a stream's schema in wire order (empty for raw frames)."""
    schema = STREAMS[stream].schema
    if schema is None:
        return []
    return [(f.name, f.type) for f in msgspec.structs.fields(schema)]
