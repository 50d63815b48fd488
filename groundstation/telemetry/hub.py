"""The telemetry hub ``quad-sitl up`` hosts: a Zenoh router on the Zenoh
convention's address, tcp/127.0.0.1:7447, started as a child through
groundstation.sitl.runner (``python -m groundstation.telemetry.router``), so that with no
options the vehicles, ``quad-gcs watch``/``record`` and any plain Zenoh client (whose
default is to connect there) meet. The FCs are its clients (:func:`fc_connect`); every
vehicle uses the one hub, told apart by the sysid in its keys.

The ``--zenoh-*`` options beside the hub (:func:`refuse_unused`, :func:`hub_endpoints`):
``--zenoh-listen EP,...`` is honoured by the hub, which listens there too (one router for
every vehicle, so no per-vehicle offset), and said on each vehicle line;
``--zenoh-lease-ms`` is the FCs' as given; ``--zenoh-mode peer`` and ``--zenoh-connect`` are
refused with the reason (the FCs are the hub's clients and connect to it; ``--zenoh-hub
none`` gives them as given). With ``--telemetry off`` every telemetry option is refused: it
would do nothing.

A port already taken is found before anything starts (a bind on it, as the router would)
and refused naming the port and the ways out: ``--zenoh-hub tcp/127.0.0.1:PORT`` (the FCs
then connect there), ``--zenoh-hub none`` (no hub: the Zenoh options as given) or
``--telemetry off``.
"""

from __future__ import annotations

import argparse
import errno
import re
import socket
from pathlib import Path

from common.argv import OptionUnused
from common.telemetry import fc_options
from common.telemetry.options import (
    DEFAULT_HUB,
    check_endpoint,
    offset_endpoints,
    split_endpoints,
)
from groundstation.sitl import runner

HUB_READY_S = 30.0  # wall s: a router says READY in about a second; this is its deadline

_TCP = re.compile(r"^tcp/(\d+\.\d+\.\d+\.\d+):(\d+)$")


class HubTaken(OSError):
    """The hub's address is in use by another process (the launcher: error, exit 2)."""


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--zenoh-hub", default=DEFAULT_HUB,
                    help="with telemetry: run the Zenoh router the vehicles and ground "
                         "stations meet at, listening here (default %(default)s, the Zenoh "
                         "convention; none = no router, the --zenoh-* options as given)")


def hub_of(a: argparse.Namespace) -> str | None:
    """The hub endpoint the launcher runs, or None (telemetry off, or --zenoh-hub none)."""
    if a.telemetry == "off" or a.zenoh_hub in ("", "none"):
        return None
    return check_endpoint(a.zenoh_hub, listen=True)


def given_of(a: argparse.Namespace) -> set[str]:
    """The options the command line gave (common.argv.given_options, kept by the launcher's
    main as ``a.given``); none known: the defaults all round."""
    return set(getattr(a, "given", ()))


def refuse_unused(a: argparse.Namespace) -> None:
    """OptionUnused for a telemetry option given that would do nothing as combined."""
    given = given_of(a)
    if a.telemetry == "off" and "zenoh_hub" in given:
        raise OptionUnused("--zenoh-hub: telemetry is off (--telemetry off), so no hub runs; "
                           "drop it, or use --telemetry zenoh")
    fc_options.refuse_unused(a, given)
    if a.telemetry == "off":
        return
    hub = hub_of(a)
    if hub is None:
        return  # no hub: every --zenoh-* option goes to the FCs as given
    if "zenoh_mode" in given and a.zenoh_mode != "client":
        raise OptionUnused(f"--zenoh-mode {a.zenoh_mode}: beside the hub ({hub}) every FC is "
                           "the hub's client; --zenoh-hub none runs the FCs as peers")
    if "zenoh_connect" in given:
        raise OptionUnused(f"--zenoh-connect {a.zenoh_connect}: beside the hub every FC "
                           f"connects to the hub ({hub}); --zenoh-hub EP runs the hub there, "
                           "--zenoh-hub none connects the FCs where --zenoh-connect says")


def hub_endpoints(a: argparse.Namespace) -> str | None:
    """What the hub listens on: its endpoint, then --zenoh-listen's if given
    (comma-separated); None when no hub runs."""
    hub = hub_of(a)
    if hub is None:
        return None
    extra = [] if "zenoh_listen" not in given_of(a) else split_endpoints(a.zenoh_listen)
    return ",".join([hub, *(check_endpoint(ep, listen=True) for ep in extra if ep != hub)])


def check_free(endpoint: str) -> None:
    """HubTaken if a TCP listener already holds the hub's address (IPv4 TCP endpoints; the
    router reports any other failure itself)."""
    m = _TCP.match(endpoint)
    if m is None:
        return
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as zenoh's listener
        s.bind((m.group(1), int(m.group(2))))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise HubTaken(taken_message(endpoint)) from None
        raise
    finally:
        s.close()


def taken_message(endpoint: str) -> str:
    return (f"telemetry hub {endpoint} is taken (another quad-sitl up, Zenoh router or "
            f"zenohd listens there): stop it, or choose --zenoh-hub tcp/127.0.0.1:PORT, "
            f"--zenoh-hub none or --telemetry off")


def start_hub(endpoint: str, log_dir: Path) -> runner.Child:
    """The router child listening on ``endpoint`` (comma-separated: each of them), started
    and READY (HubTaken if a port is in use, before or as it starts)."""
    return hub_ready(launch_hub(endpoint, log_dir), endpoint)


def launch_hub(endpoint: str, log_dir: Path) -> runner.Child:
    """The router child started, not waited for (HubTaken if a port is in use now): the
    vehicles start beside it, their Zenoh clients wait for it (common.telemetry.session)."""
    for ep in split_endpoints(endpoint):
        check_free(ep)
    return runner.launch("zenoh-hub", ["groundstation.telemetry.router", "--listen",
                                       endpoint], log_dir)


def hub_ready(router: runner.Child, endpoint: str) -> runner.Child:
    """Wait for a launched router's READY (HubTaken if its port was taken as it started)."""
    try:
        router.wait_ready(HUB_READY_S)
    except runner.ProcessFailed as exc:
        if "is taken" in str(exc) or "already in use" in str(exc):
            raise HubTaken(taken_message(endpoint)) from None
        raise
    return router


def fc_connect(a: argparse.Namespace) -> list[str]:
    """FC options that make every vehicle a client of the hub (after the forwarded ones, so
    they win). Clients, not peers: a router forwards its clients' samples to every peer and
    client attached to it, while peers with gossip off (ours) expect to meet each other
    directly and, through a router alone, were seen to hear nothing."""
    hub = hub_of(a)
    if hub is None:
        return []
    return ["--zenoh-mode", "client", "--zenoh-connect", hub, "--zenoh-listen", "none"]


def note(a: argparse.Namespace, instance: int) -> str:
    """The vehicle line's telemetry part: where a Zenoh subscriber finds this FC."""
    if a.telemetry == "off":
        return "; telemetry off"
    hub = hub_of(a)
    if hub is not None:
        how = "" if hub == DEFAULT_HUB else f" --zenoh-connect {hub}"
        also = (hub_endpoints(a) or hub).split(",")[1:]
        beside = f", which also listens on {','.join(also)}" if also else ""
        return f"; zenoh via the hub {hub}{beside} (quad-gcs watch{how})"
    listen = offset_endpoints(a.zenoh_listen, instance)
    reach = a.zenoh_connect if listen == "none" or listen.endswith(":0") else listen
    return (f"; zenoh {a.zenoh_mode} listen={listen} connect={a.zenoh_connect} "
            f"(quad-gcs watch --zenoh-connect {reach})")
