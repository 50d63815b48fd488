"""``quad-gcs watch [--vehicle N|all]``: a live view of every vehicle on the Zenoh network.

Per vehicle: link (up, silent, LOST), mode and armed state, position (ENU, m), tracking
errors, rotor speeds, sample rate, age of the last sample and one-way latency. A vehicle
whose liveliness token goes (process ended, or silent past its lease) is shown LOST at
once; one whose token is there but sends nothing for ``SILENT_S`` is shown silent.

On a terminal it is a rich live table; with ``--plain`` (or when stdout is not a terminal)
it prints one line per event (``vehicle N up``, ``vehicle N LOST``) and a status line per
vehicle every ``--interval`` s, for scripts and tests (:func:`plain_line`: ``key=value``
fields, several numbers comma-separated, no empty field; :func:`parse_plain_line` reads it).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from common import telemetry as tm
from common.clock import prepare_realtime
from common.mavlink.modes import mode_name
from groundstation.telemetry.record import say, vehicle_arg

SILENT_S = 1.0


@dataclass
class VehicleView:
    sysid: int
    alive: bool = True
    lost_at: float | None = None
    last_rx: float = 0.0
    samples: int = 0
    latest: dict[str, Any] = field(default_factory=dict)
    tick: tm.Tick | None = None  # the last tick sample, not yet split into ``latest``
    latency_ms: float = 0.0
    rate_hz: float = 0.0
    _rate_n: int = 0
    _rate_t: float = 0.0

    def link(self, now: float) -> str:
        if not self.alive:
            return "LOST"
        return "silent" if now - self.last_rx > SILENT_S else "up"


class Watcher:
    """State of every vehicle seen; fed from zenoh threads, read by the display."""

    def __init__(self, plain: bool) -> None:
        self.vehicles: dict[int, VehicleView] = {}
        self.lock = threading.Lock()
        self.plain = plain

    def _view(self, sysid: int) -> VehicleView:
        v = self.vehicles.get(sysid)
        if v is None:
            v = self.vehicles[sysid] = VehicleView(sysid, last_rx=time.monotonic())
        return v

    def on_alive(self, sysid: int, up: bool) -> None:
        with self.lock:
            v = self._view(sysid)
            v.alive, v.lost_at = up, None if up else time.monotonic()
        if self.plain:
            say(f"vehicle {sysid} {'up' if up else 'LOST'}")

    def on_sample(self, r: tm.Received) -> None:
        if r.stream == "mavlink_out":
            return
        now = time.monotonic()
        with self.lock:
            v = self._view(r.sysid)
            v.last_rx = now
            v.samples += 1
            v.latest[r.stream] = r.value
            if r.stream == "attitude":
                self._timing(v, now, r.recv_ns, r.value.pub_ns)

    def on_tick(self, sysid: int, t: tm.Tick, recv_ns: int) -> None:
        """A whole tick: kept as it came, split into streams only when shown (4 Hz, not
        500 Hz)."""
        now = time.monotonic()
        with self.lock:
            v = self._view(sysid)
            v.last_rx = now
            v.samples += 1
            v.tick = t
            if t.attitude is not None:
                self._timing(v, now, recv_ns, t.pub_ns)

    @staticmethod
    def _timing(v: VehicleView, now: float, recv_ns: int, pub_ns: int) -> None:
        v.latency_ms = 0.9 * v.latency_ms + 0.1 * (recv_ns - pub_ns) * 1e-6
        v._rate_n += 1
        if now - v._rate_t >= 1.0:
            v.rate_hz = v._rate_n / (now - v._rate_t) if v._rate_t else 0.0
            v._rate_n, v._rate_t = 0, now

    def rows(self) -> list[dict[str, str]]:
        now = time.monotonic()
        out = []
        with self.lock:
            for sysid in sorted(self.vehicles):
                v = self.vehicles[sysid]
                if v.tick is not None:
                    try:
                        v.latest.update(tm.split_tick(v.tick))
                    except TypeError:
                        pass  # a body of another length: not this build's schema
                    v.tick = None
                m, p = v.latest.get("mode"), v.latest.get("position")
                e, r = v.latest.get("smc_error"), v.latest.get("rotor_cmd")
                prog = v.latest.get("mission_progress")
                mode = mode_name((m.main_mode, m.sub_mode)) if m else "-"
                out.append({
                    "vehicle": str(sysid), "link": v.link(now),
                    "mode": mode + (" armed" if m and m.armed else " disarmed" if m else ""),
                    "t_s": f"{p.t_us * 1e-6:.2f}" if p else "-",
                    "pos_enu_m": f"{p.x_m:6.2f} {p.y_m:6.2f} {p.z_m:6.2f}" if p else "-",
                    "err_xyz_m": f"{e.e_x_m:+.3f} {e.e_y_m:+.3f} {e.e_z_m:+.3f}" if e else "-",
                    "err_rpy_rad": f"{e.e_phi_rad:+.3f} {e.e_theta_rad:+.3f} "
                                   f"{e.e_psi_rad:+.3f}" if e else "-",
                    "omega_radps": " ".join(f"{w:4.0f}" for w in (
                        r.omega1_radps, r.omega2_radps, r.omega3_radps, r.omega4_radps))
                    if r else "-",
                    "mission": f"{prog.current_seq}/{prog.count}" if prog else "-",
                    "rate_hz": f"{v.rate_hz:.0f}", "age_s": f"{now - v.last_rx:.1f}",
                    "latency_ms": f"{v.latency_ms:.2f}"})
        return out


TITLE = "Zenoh telemetry (uav/*)"
COLUMNS = ("vehicle", "link", "mode", "t_s", "pos_enu_m", "err_xyz_m", "err_rpy_rad",
           "omega_radps", "mission", "rate_hz", "age_s", "latency_ms")
LINK_STYLE = {"up": "green", "silent": "yellow", "LOST": "bold red"}
CARD_LINES = (("mode", "mode"), ("t s", "t_s"), ("pos ENU m", "pos_enu_m"),
              ("err xyz m", "err_xyz_m"), ("err rpy rad", "err_rpy_rad"),
              ("omega rad/s", "omega_radps"), ("mission", "mission"), ("rate Hz", "rate_hz"),
              ("age s", "age_s"), ("latency ms", "latency_ms"))


def _table(rows: list[dict[str, str]]) -> Any:
    """One line per vehicle (needs about 180 columns)."""
    from rich.table import Table

    t = Table(title=TITLE, expand=False)
    for c in COLUMNS:
        t.add_column(c, no_wrap=True)
    for r in rows:
        t.add_row(*(f"[{LINK_STYLE[r['link']]}]{r[c]}[/]" if c == "link" else r[c]
                    for c in COLUMNS))
    return t


def _cards(rows: list[dict[str, str]]) -> Any:
    """One small panel per vehicle, side by side as the width allows (narrow terminals:
    the table squeezed into 80 columns wrapped every number over several lines)."""
    from rich.columns import Columns
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    panels = []
    for r in rows:
        g = Table.grid(padding=(0, 1))
        g.add_column(style="bold", no_wrap=True)
        g.add_column(no_wrap=True)
        for label, k in CARD_LINES:
            g.add_row(label, r[k])
        panels.append(Panel(g, expand=False, title=f"vehicle {r['vehicle']} "
                            f"[{LINK_STYLE[r['link']]}]{r['link']}[/]"))
    return Group(Text(TITLE, style="bold"), Columns(panels) if panels else Text("-"))


class View:
    """What the live display shows: the table if the terminal is wide enough for it, else
    a panel per vehicle; and a line while no vehicle has been seen."""

    def __init__(self, rows: list[dict[str, str]]) -> None:
        self.rows = rows

    def __rich_console__(self, console: Any, options: Any) -> Any:
        from rich.text import Text

        table = _table(self.rows)
        natural = console.measure(table, options=options.update_width(100_000)).maximum
        if natural <= options.max_width:
            yield table
        else:
            yield _cards(self.rows)
        if not self.rows:
            yield Text("no vehicle seen yet (liveliness uav/*/alive)", style="yellow")


def plain_line(row: dict[str, str]) -> str:
    """A status line for scripts: ``status key=value ...``, every value one token with no
    empty field: several numbers comma-separated (``pos_enu_m=1.00,-2.00,3.00``), the mode
    name with ``_`` for spaces and the armed state on its own (``mode=AUTO.MISSION
    armed=yes``), ``-`` for nothing yet."""
    out = []
    for k, v in row.items():
        if k == "mode":
            name, _, armed = v.rpartition(" ") if v.endswith("armed") else (v, "", "")
            out.append(f"mode={'_'.join(name.split()) or '-'}")
            out.append(f"armed={dict(armed='yes', disarmed='no').get(armed, '-')}")
        else:
            out.append(f"{k}={','.join(v.split()) or '-'}")
    return "status " + " ".join(out)


def parse_plain_line(line: str) -> dict[str, str | tuple[float, ...]]:
    """A ``status`` line of :func:`plain_line` back into fields: numbers as tuples of
    floats (one or more), names as strings. Raises ValueError for a malformed line."""
    head, *fields = line.split()
    if head != "status":
        raise ValueError(f"not a status line: {line!r}")
    out: dict[str, str | tuple[float, ...]] = {}
    for f in fields:
        k, sep, v = f.partition("=")
        if not sep or not k or not v or "" in v.split(","):
            raise ValueError(f"status field {f!r}: expected KEY=VALUE, no empty value")
        try:
            out[k] = tuple(float(x) for x in v.split(","))
        except ValueError:
            out[k] = v
    return out


def _poll(sub: tm.TelemetrySubscriber, stop: threading.Event) -> None:
    while not stop.wait(1.0):
        sub.poll_alive(0.3)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--vehicle", default="all", help="sysid or all (default all)")
    ap.add_argument("--plain", action="store_true", help="event and status lines, no table")
    ap.add_argument("--interval", type=float, default=0.25, help="refresh period, s")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    tm.add_arguments(ap)


def watch(a: argparse.Namespace) -> int:
    settings = tm.settings_from_args(a)
    sysid = vehicle_arg(a.vehicle)
    plain = a.plain or not sys.stdout.isatty()
    sys.setswitchinterval(tm.SUBSCRIBER_SWITCH_INTERVAL_S)
    w = Watcher(plain)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    t_end = time.monotonic() + a.duration if a.duration else None
    streams = [s for s in tm.STREAMS if s != "mavlink_out"]
    with tm.TelemetrySubscriber(settings, sysid, w.on_sample, w.on_alive, streams,
                                on_tick=w.on_tick) as sub:
        threading.Thread(target=_poll, args=(sub, stop), daemon=True).start()
        if not plain:
            import rich.live  # noqa: F401 (imported before the freeze below)
        prepare_realtime(0)  # start-up objects out of the collector's sight (common.clock)
        say(f"READY watching={tm.key(sysid or '*', '**')}")
        if plain:
            while not stop.wait(a.interval) and (t_end is None or time.monotonic() < t_end):
                for r in w.rows():
                    say(plain_line(r))
        else:
            from rich.live import Live

            with Live(View(w.rows()), auto_refresh=False) as live:
                live.refresh()
                while not stop.wait(a.interval) and (t_end is None or
                                                     time.monotonic() < t_end):
                    live.update(View(w.rows()), refresh=True)
        stop.set()  # ends the liveliness poller before the session closes
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quad-gcs watch", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    try:
        return watch(ap.parse_args(argv))
    except ValueError as exc:
        print(f"quad-gcs watch: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
