"""The Zenoh half of ``common`` (docs/architecture.md section 10): the only package that imports
zenoh.

A facade: ``from common import telemetry as tm; tm.TelemetrySubscriber(...)``. The code
lives in modules of one role each:

- :mod:`.schema`: keys, the msgspec schemas and streams, encode/decode (no zenoh);
- :mod:`.options`: :class:`ZenohSettings` and the command-line options (no zenoh);
- :mod:`.session`: opening and closing sessions, the router;
- :mod:`.publisher`: :class:`VehiclePublisher`, the FC side (publishers with
  CongestionControl.DROP, the liveliness token, queryables);
- :mod:`.subscriber`: :class:`TelemetrySubscriber`, the ground side.
"""

from __future__ import annotations

from common.telemetry.options import (
    CLIENT_CONNECT_TIMEOUT_MS,
    DEFAULT_HUB,
    DEFAULT_LEASE_MS,
    WAIT_BEFORE_DROP_US,
    ZenohSettings,
    add_arguments,
    check_endpoint,
    offset_endpoints,
    parse_decimation,
    settings_from_args,
    split_endpoints,
)
from common.telemetry.publisher import VehiclePublisher
from common.telemetry.schema import (
    JSON_ENCODING,
    LAYOUTS,
    MAVLINK_ENCODING,
    PLAN,
    ROOT,
    SCHEMA_ENCODING,
    SCHEMA_VERSION,
    STREAMS,
    TICK,
    TICK_STREAMS,
    Attitude,
    Header,
    MissionProgress,
    ModeState,
    Position,
    Reference,
    RotorCmd,
    SmcError,
    SmcSurface,
    SmcTerms,
    Stream,
    TelemetryConfigError,
    Text,
    Tick,
    decode,
    encode,
    encode_json,
    key,
    parse_key,
    schema_fields,
    schema_types,
    split_tick,
)
from common.telemetry.session import close_session, open_session, run_router
from common.telemetry.subscriber import (
    READER_BATCH,
    READER_CAPACITY,
    SUBSCRIBER_SWITCH_INTERVAL_S,
    Received,
    SubscriberCounters,
    TelemetrySubscriber,
)

__all__ = [
    # schema
    "JSON_ENCODING", "LAYOUTS", "MAVLINK_ENCODING", "PLAN", "ROOT", "SCHEMA_ENCODING",
    "SCHEMA_VERSION",
    "STREAMS", "TICK", "TICK_STREAMS", "Attitude", "Header", "MissionProgress", "ModeState",
    "Position", "Reference", "RotorCmd", "SmcError", "SmcSurface", "SmcTerms", "Stream",
    "TelemetryConfigError", "Text", "Tick", "decode", "encode", "encode_json", "key",
    "parse_key", "schema_fields", "schema_types", "split_tick",
    # options
    "CLIENT_CONNECT_TIMEOUT_MS", "DEFAULT_HUB", "DEFAULT_LEASE_MS", "WAIT_BEFORE_DROP_US",
    "ZenohSettings", "add_arguments",
    "check_endpoint", "offset_endpoints", "parse_decimation", "settings_from_args",
    "split_endpoints",
    # session, publisher, subscriber
    "close_session", "open_session", "run_router", "VehiclePublisher", "READER_BATCH",
    "READER_CAPACITY", "SUBSCRIBER_SWITCH_INTERVAL_S", "Received", "SubscriberCounters",
    "TelemetrySubscriber",
]
