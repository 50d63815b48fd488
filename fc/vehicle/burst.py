"""The FC's lockstep loop in compiled code while its ticks are plain (issue 23 item 1,
docs/architecture.md section 8): wait for our plant's state step on the socket, take it,
run the tick (armed on the plan, or disarmed), send the rotor commands, take the sample
(before the tick flying the EKF, after the send flying the truth), frame the log record,
tick after tick, in one call that returns to Python for anything that is not a plain tick.

A plain tick is one fc.process and fc.vehicle.vehicle.Vehicle would run on a datagram from
the plant's address that decodes as our plant's step (common.hil.parse_step_into) newer
than the last, disarmed (Flight.tick zeroes the outputs; every failsafe check is armed
only) or on the plan with nothing for a failsafe or the flight's logic to do: the
attitude within the failure detector's common case, no item of the plan due, no disarm
on the ground (the time landed is kept as Flight._detect_landing keeps it), flying the EKF
no IMU or GPS loss. The kernels are the ones the Python path calls,
in its order (``estimate_step``, ``plan_tick``, ``actuator_packet_into``,
``record_packet_into``), so the numbers and the bytes are the same. A tick the burst
cannot decide is handed back before anything of it is done (STOP_FOREIGN: Python takes
the datagram as it would have), or, flying the EKF, once the filter has run on it
(STOP_STAGE, STAGE_ESTIMATED: Python flies the rest); a packet a kernel declines mid-tick
(a value past its field) stops it at that stage and Python finishes the tick. The log's
records are framed into an arena, stamped as the Python path stamps them, and handed to
the log in one piece after the burst.

Only while nothing needs Python every tick (:meth:`FcBurst.plain`): lockstep on our
plant's unsigned UDP link, disarmed or armed on the plan, no crash, no geofence, no telemetry
observer, nothing of a failsafe under way; and up to the next GCS poll or load figure
(STOP_WAIT), or a ground station's datagram.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common import mavlink as ml
from common.hil import (
    LOG_ORDER,
    N_ACTUATOR_VALUES,
    N_DFA_VALUES,
    N_STEP_PACKETS,
    N_STEP_VALUES,
    STEP_BUF_BYTES,
    V_GPS,
    PlantStep,
    StepPackets,
    actuator_packet_into,
    parse_step_into,
    step_has_fix,
)
from common.jit import exact_kernel
from common.jit_socket import (
    EAGAIN,
    SOCKADDR_BYTES,
    address_of,
    monotonic_ns,
    pollfds_of,
    recv_from,
    same_address,
    send_to,
    sockaddr_of,
    wait_any_readable,
)
from common.mavlink.compiled import LAYOUT, PACKET_MAX
from common.mavlink.modes import OFFBOARD
from common.state_layout import N_STATE, X_OMEGA0, X_PHI, X_THETA
from fc.core.control import C_DT, N_REF, O_OMEGA, R_POS
from fc.core.ekf_math import ES_GPS_AIDED, ES_LAST_FUSED_T, SENSOR_GPS, SENSOR_IMU
from fc.core.guidance import reference_at
from fc.core.sample_book import SAMPLE_REFUSED, SAMPLE_TAKEN, estimate_step
from fc.core.tick import grounded, plan_tick
from fc.vehicle.estimation import BOOK_CONST, IMU_LAST_AT
from fc.vehicle.failsafes import FailsafeAction
from fc.vehicle.flight import Events, Source
from fc.vehicle.record import RECORD_NAME_CODES, record_packet_into

# Why a burst ended (module docstring).
STOP_FOREIGN = 0  # a datagram that is not a plain tick: in the input buffer, for Python
STOP_WAIT = 1  # the next GCS poll or load figure is due, a ground station spoke, a signal
STOP_TICKS = 2  # the tick budget
STOP_STAGE = 3  # a tick stopped at IO_STAGE: Python finishes it
STOP_RECV_ERROR = 4  # recvfrom failed (an ICMP error): counted, as the link counts it
# How far a tick stopped by STOP_STAGE got.
STAGE_ESTIMATED = 3  # flying the EKF: the filter ran on the step; the tick is not plain
STAGE_CONTROLLED = 1  # the controller ran; the actuator packet was declined: not sent
STAGE_SENT = 2  # sent and the sample taken; the log record was declined

# The burst's int64 slots: in, out or both.
IO_STATE_T_US = 0  # in/out: the last state flown (Vehicle.state_t_us)
IO_SEQ = 1  # in/out: the plant link's next MAVLink sequence number
IO_TICKS = 2  # out: ticks run whole
IO_BYTES_IN = 3  # out: the steps' bytes
IO_PACKETS_OUT = 4  # out: actuator datagrams sent
IO_BYTES_OUT = 5  # out: their bytes
IO_SEND_ERRORS = 6  # out
IO_N = 7  # out: the last datagram's length, or -errno
IO_STAGE = 8  # out: STOP_STAGE's stage
IO_WALL_NS = 9  # out: when the last step came (monotonic)
IO_DEADLINE_NS = 10  # in: return by then (the next GCS poll or load figure)
IO_SPIN_NS = 11  # in: poll the plant's socket this long before sleeping
IO_IDLE_NS = 12  # out: time spent waiting
IO_MAX_TICKS = 13  # in: the tick budget
IO_SAMPLES = 14  # out: samples the estimator took
IO_BAD_SAMPLES = 15  # out: samples it refused
IO_ON_GROUND = 16  # out: the last tick's landed test
IO_ACT_END = 17  # out: the last actuator packet's length
IO_MAIN_MODE = 18  # in: the record's mode
IO_SUB_MODE = 19  # in
IO_GCS_READY = 20  # out: 1 if a ground station's socket had input
IO_T_US = 21  # out: the last step's time (a tick STOP_STAGE stopped: its own)
IO_EPOCH_US = 22  # in: the log's epoch (FlightLog.epoch_us)
IO_LOG_BYTES = 23  # out: the log records' bytes in the arena
IO_LAST_STEP_N = 24  # out: the last whole tick's step datagram's length
IO_PACKETS_IN = 25  # out: the steps' packets
IO_LOG_RECORDS = 26  # out: the log records in the arena
IO_OFFBOARD_UNTIL_NS = 27  # in: a step that comes later is Python's (Flight.offboard_lost)
N_IO = 28
NEVER_NS = 2 ** 62

# Its float64 slots.
F_T_S = 0  # in/out: Flight.t_s
F_DT_S = 1  # in/out: Flight.dt_s
F_COS_TILT_MIN = 2  # in: the attitude failure detector's common case (AttitudeFailure)
F_NEXT_PROGRESS_S = 3  # in: the plan's next item done, or its end (Flight._plan_progress)
F_LANDING_AFTER_S = 4  # in: Flight.landing_after_s
F_IDLE_A = 5  # in: the battery model's
F_LOAD_A = 6
F_OMEGA_MAX = 7  # in: rad/s
F_IMU_LOSS_S = 8  # in: COM_IMU_LOSS_T (flying the EKF)
F_GPS_LOSS_S = 9  # in: COM_POS_FS_DELAY (flying the EKF)
F_LANDED_SINCE_S = 10  # in/out: Flight.landed_since (NaN: None)
F_LANDED_NEXT_S = 11  # the tick ahead's landed_since, taken when it is flown
F_DISARM_LAND_S = 12  # in: COM_DISARM_LAND
N_F = 13

MAX_TICKS = 500
"""A burst's tick budget: how often Python looks at its stop flag, and the log's room."""
# The log's records of a tick, in Vehicle.log_tick's order: the step's packets as
# common.hil.StepPackets gives them (LOG_ORDER), then the record.
RECORDS_PER_TICK = N_STEP_PACKETS + 1  # at most
STAMP_BYTES = 8  # a .tlog record's big-endian us (common.mavlink.tlog)
_TICK_BYTES = STEP_BUF_BYTES + PACKET_MAX + RECORDS_PER_TICK * STAMP_BYTES  # at most
LANDED_REF_Z_M = 0.01  # Flight._detect_landing: the reference at the ground
NO_EVENT_S = math.inf


@exact_kernel
def _next_datagram(pollfds: Any, fd: int, inbuf: Any, src: Any, src_len: Any,
                   io: Any) -> int:
    """The next datagram on the plant's socket ``fd``: poll it for IO_SPIN_NS, then sleep
    on every socket of ``pollfds`` (the plant's first) up to IO_DEADLINE_NS. Its length;
    -EAGAIN: the deadline, or a ground station's socket has input (IO_GCS_READY); other
    -errno."""
    t0 = monotonic_ns()
    while True:  # bounded by the deadline
        n = recv_from(fd, inbuf, src, src_len)
        now = monotonic_ns()
        if n != -EAGAIN or now >= io[IO_DEADLINE_NS]:
            io[IO_IDLE_NS] += now - t0
            return int(n)
        if now - t0 >= io[IO_SPIN_NS]:
            ready = wait_any_readable(pollfds, io[IO_DEADLINE_NS] - now)
            if ready != 0:  # timed out, a signal, or a ground station first
                io[IO_GCS_READY] = 1 if ready > 0 else 0
                io[IO_IDLE_NS] += monotonic_ns() - t0
                return -EAGAIN


@exact_kernel
def _plain_ahead(x12: Any, t_s: float, xs: Any, x: Any, table: Any, ref_scratch: Any,
                 armed: bool, f: Any) -> bool:
    """Nothing of the tick at ``t_s`` on state ``x12`` is Python's: disarmed (Flight.tick
    only zeroes the outputs and the failsafes' checks are armed only), or the attitude
    failure detector's common case, no plan item due, no disarm on the ground; the landed
    time it would leave into F_LANDED_NEXT_S (Flight._detect_landing, module docstring)."""
    if not armed:
        f[F_LANDED_NEXT_S] = f[F_LANDED_SINCE_S]
        return True
    if not math.cos(x12[X_PHI]) * math.cos(x12[X_THETA]) > f[F_COS_TILT_MIN]:
        return False
    if t_s >= f[F_NEXT_PROGRESS_S]:
        return False
    f[F_LANDED_NEXT_S] = math.nan
    if t_s >= f[F_LANDING_AFTER_S]:
        for i in range(N_STATE):
            xs[i] = x[i]
        for i in range(X_OMEGA0):
            xs[i] = x12[i]
        reference_at(table, t_s, ref_scratch)
        if grounded(xs) and ref_scratch[R_POS + 2] <= LANDED_REF_Z_M:
            since = t_s if math.isnan(f[F_LANDED_SINCE_S]) else f[F_LANDED_SINCE_S]
            if f[F_DISARM_LAND_S] > 0 and t_s - since >= f[F_DISARM_LAND_S]:
                return False  # landed long enough: the disarm is Python's
            f[F_LANDED_NEXT_S] = since
    return True


@exact_kernel
def _estimate_fine(est: Any, book: Any, imu_at: int, t_s: float, f: Any) -> bool:
    """Flying the EKF, the estimate failsafes have nothing to do at ``t_s``
    (Failsafes.check_estimate: neither Estimation.imu_lost nor Estimation.gps_lost)."""
    fused, came = est[ES_LAST_FUSED_T + SENSOR_IMU], book[imu_at]
    if not (fused < 0 and came < 0):
        first = came if came < fused else fused  # Python's min(fused, came)
        if t_s - first > f[F_IMU_LOSS_S]:
            return False
    last = est[ES_LAST_FUSED_T + SENSOR_GPS]
    return not (est[ES_GPS_AIDED] > 0.5 and last >= 0 and t_s - last > f[F_GPS_LOSS_S])


@exact_kernel
def _fly_step(x12: Any, truth: Any, flown_truth: Any, t_us: int, x: Any, cfg: Any,
              table: Any, ref: Any, gains: Any, cstate: Any, out: Any, batt: Any,
              armed: bool, io: Any, f: Any) -> None:
    """Flight.set_state on ``x12`` (the truth, or the estimate), then Flight.tick: armed,
    its tick on the plan (fc.core.tick), else the outputs zeroed and the reference read;
    the step's truth kept (Vehicle.truth_x12)."""
    for i in range(X_OMEGA0):
        flown_truth[i] = truth[i]
    t_s = t_us * 1e-6
    dt = t_s - f[F_T_S]
    if 0.0 < dt < 0.1:
        cfg[C_DT] = dt
        f[F_DT_S] = dt
    for i in range(X_OMEGA0):
        x[i] = x12[i]
    f[F_T_S] = t_s
    f[F_LANDED_SINCE_S] = f[F_LANDED_NEXT_S]
    io[IO_STATE_T_US] = t_us
    if armed:
        on_ground = plan_tick(table, t_s, ref, gains, cfg, x, cstate, out, batt, f[F_IDLE_A],
                              f[F_LOAD_A], f[F_DT_S], f[F_OMEGA_MAX])
    else:
        on_ground = grounded(x)
        for i in range(out.size):
            out[i] = 0.0
        reference_at(table, t_s, ref)
    io[IO_ON_GROUND] = 1 if on_ground else 0


@exact_kernel
def _take_sample(values: Any, at: int, gps_at: int, geo: Any, meas: Any, est: Any, ecfg: Any,
                 ex12: Any, book: Any, const: Any, io: Any) -> None:
    """Estimation.take_step (flying the truth: after the send)."""
    taken = estimate_step(values, at, gps_at, geo, meas, est, ecfg, ex12, book, const)
    if taken != SAMPLE_TAKEN:
        io[IO_BAD_SAMPLES] += 1
    if taken != SAMPLE_REFUSED:
        io[IO_SAMPLES] += 1


@exact_kernel
def _record_into(arena: Any, at: int, stamp_us: int, data: Any, start: int, end: int) -> int:
    """One .tlog record at ``arena[at:]``: the big-endian stamp, then ``data[start:end]``."""
    for k in range(STAMP_BYTES):
        arena[at + k] = (stamp_us >> (8 * (STAMP_BYTES - 1 - k))) & 0xFF
    at += STAMP_BYTES
    for i in range(start, end):
        arena[at] = data[i]
        at += 1
    return at


@exact_kernel
def _keep(arena: Any, stamp_us: int, inbuf: Any, n: int, ends: Any, rec_buf: Any,
          rec_n: int, last_step: Any, io: Any) -> None:
    """The tick's log records after the arena's IO_LOG_BYTES (the step's packets, then the
    record, each stamped as TlogWriter.write_packets stamps them), and its step datagram
    kept (Vehicle.state_bufs)."""
    at = io[IO_LOG_BYTES]
    for p in LOG_ORDER:
        start = 0 if p == 0 else ends[p - 1]
        if ends[p] > start:  # HIL_GPS: only with a fix
            at = _record_into(arena, at, stamp_us, inbuf, start, ends[p])
            io[IO_LOG_RECORDS] += 1
    io[IO_LOG_BYTES] = _record_into(arena, at, stamp_us, rec_buf, 0, rec_n)
    io[IO_LOG_RECORDS] += 1
    for i in range(n):
        last_step[i] = inbuf[i]
    io[IO_LAST_STEP_N] = n


@exact_kernel
def _count_step(ends: Any, n: int, io: Any) -> int:
    """The step's bytes and packets counted (the link's counters); where its fix's values
    are in the step's value vector, -1: no fix."""
    io[IO_BYTES_IN] += n
    with_gps = step_has_fix(ends)
    io[IO_PACKETS_IN] += N_STEP_PACKETS if with_gps else N_STEP_PACKETS - 1
    return V_GPS if with_gps else -1


@exact_kernel
def _send(fd: int, buf: Any, n: int, addr: Any, io: Any) -> None:
    """``buf[:n]`` to ``addr``, counted as UdpLink counts a send."""
    if send_to(fd, buf, n, addr) < 0:
        io[IO_SEND_ERRORS] += 1
    else:
        io[IO_PACKETS_OUT] += 1
        io[IO_BYTES_OUT] += n


@exact_kernel
def fc_burst(pollfds: Any, fd: int, plant_addr: Any, inbuf: Any, src: Any, src_len: Any,
             layout: Any, scratch: Any, values: Any, ends: Any, x12: Any, flown_x12: Any,
             xs: Any, x: Any,
             cfg: Any, table: Any, ref: Any, ref_scratch: Any, gains: Any, cstate: Any,
             out: Any, batt: Any, meas: Any, est: Any, ecfg: Any, ex12: Any, book: Any,
             const: Any, geo: Any, sensor_at: int, use_ekf: bool, imu_at: int, act_buf: Any,
             act_values: Any, rec_buf: Any, rec_values: Any, name_codes: Any, armed: bool,
             sysid: int, compid: int, last_step: Any, arena: Any, io: Any,
             f: Any) -> int:
    """Plain ticks, each on the next step of the plant, until one is not (module
    docstring): why it stopped (STOP_*)."""
    for _ in range(io[IO_MAX_TICKS]):
        n = _next_datagram(pollfds, fd, inbuf, src, src_len, io)
        io[IO_N] = n
        if n < 0:
            return STOP_WAIT if n == -EAGAIN else STOP_RECV_ERROR
        if not same_address(src, plant_addr):
            return STOP_FOREIGN
        t_us = parse_step_into(inbuf, n, layout, scratch, values, ends, x12)
        if t_us <= io[IO_STATE_T_US] or not (
                use_ekf or _plain_ahead(x12, t_us * 1e-6, xs, x, table, ref_scratch, armed, f)):
            return STOP_FOREIGN  # not our plant's plain step (-1), a resend, or stale
        now_ns = monotonic_ns()
        if now_ns > io[IO_OFFBOARD_UNTIL_NS]:
            return STOP_FOREIGN  # OFFBOARD without a setpoint for COM_OF_LOSS_T: Python's
        io[IO_T_US], io[IO_WALL_NS] = t_us, now_ns
        gps_at = _count_step(ends, n, io)
        if use_ekf:  # the filter first: the tick flies its estimate (Vehicle.on_step)
            _take_sample(values, sensor_at, gps_at, geo, meas, est, ecfg, ex12, book, const,
                         io)
            if not ((not armed or _estimate_fine(est, book, imu_at, t_us * 1e-6, f)) and
                    _plain_ahead(ex12, t_us * 1e-6, xs, x, table, ref_scratch, armed, f)):
                io[IO_STAGE] = STAGE_ESTIMATED
                return STOP_STAGE
        flown = ex12 if use_ekf else x12
        _fly_step(flown, x12, flown_x12, t_us, x, cfg, table, ref, gains, cstate, out, batt,
                  armed, io, f)
        end = actuator_packet_into(act_buf, layout, t_us, out[O_OMEGA:O_OMEGA + 4],
                                   f[F_OMEGA_MAX], armed, True, io[IO_SEQ], sysid, compid,
                                   act_values)
        if end < 0:
            io[IO_STAGE] = STAGE_CONTROLLED
            return STOP_STAGE
        io[IO_SEQ] = (io[IO_SEQ] + 1) % 256
        io[IO_ACT_END] = end
        _send(fd, act_buf, end, plant_addr, io)
        if not use_ekf:  # flying the truth: the filter after the send
            _take_sample(values, sensor_at, gps_at, geo, meas, est, ecfg, ex12, book, const,
                         io)
        rec_n = record_packet_into(rec_buf, layout, t_us, armed, io[IO_MAIN_MODE],
                                   io[IO_SUB_MODE], x, ref, out, name_codes, io[IO_SEQ], sysid,
                                   compid, rec_values)
        if rec_n < 0:
            io[IO_STAGE] = STAGE_SENT
            return STOP_STAGE
        io[IO_SEQ] = (io[IO_SEQ] + 1) % 256
        _keep(arena, io[IO_EPOCH_US] + t_us, inbuf, n, ends, rec_buf, rec_n, last_step, io)
        io[IO_TICKS] += 1
    return STOP_TICKS


def _offboard_until_ns(f: Any, loss_s: float) -> int:
    """Armed in OFFBOARD, the wall time (monotonic ns) past which Flight.offboard_lost says
    the setpoints are lost (Failsafes.check_offboard acts on it); else never."""
    if not (f.armed and f.mode == OFFBOARD):
        return NEVER_NS
    until_s = f.offboard_last_s + loss_s
    return int(until_s * 1e9) if math.isfinite(until_s) and until_s > 0 else 0


@dataclass(slots=True)
class FcBurstEnd:
    """How a burst ended: ``why`` (STOP_*), the ticks it ran, the messages of a datagram it
    read and did not fly (STOP_FOREIGN), and whether a ground station's socket had input."""

    why: int
    ticks: int
    foreign: list[tuple[Any, Any]]
    gcs_ready: bool


class FcBurst:
    """The buffers of :func:`fc_burst` for one vehicle, its call, and what it leaves set as
    the Python path would have."""

    def __init__(self) -> None:
        self.inbuf = np.zeros(65535, dtype=np.uint8)  # as UdpLink's recvfrom reads
        self.src = np.zeros(SOCKADDR_BYTES, dtype=np.uint8)
        self.src_len = np.zeros(1, dtype=np.int32)
        self.scratch = np.zeros(PACKET_MAX, dtype=np.uint8)
        self.values = np.empty(N_STEP_VALUES)
        self.ends = np.zeros(N_STEP_PACKETS, dtype=np.int64)
        self.x12, self.flown_x12 = np.empty(X_OMEGA0), np.empty(X_OMEGA0)
        self.xs = np.empty(N_STATE)
        self.ref_scratch = np.empty(N_REF)
        self.act_buf = np.zeros(PACKET_MAX, dtype=np.uint8)
        self.act_values = np.empty(N_ACTUATOR_VALUES)
        self.rec_buf = np.zeros(PACKET_MAX, dtype=np.uint8)
        self.rec_values = np.empty(N_DFA_VALUES)
        self.last_step = np.zeros(STEP_BUF_BYTES, dtype=np.uint8)
        self.arena = np.zeros(MAX_TICKS * _TICK_BYTES, dtype=np.uint8)  # the log's records
        self.io = np.zeros(N_IO, dtype=np.int64)
        self.f = np.zeros(N_F)
        self._plant: tuple[tuple[str, int], np.ndarray] | None = None

    @property
    def idle_s(self) -> float:
        """The last burst's time spent waiting (s)."""
        return float(self.io[IO_IDLE_NS]) * 1e-9

    @staticmethod
    def plain(v: Any, observed: bool) -> bool:
        """Nothing of the next tick needs Python every tick (module docstring): vehicle
        ``v`` (fc.vehicle.vehicle.Vehicle) in lockstep on our plant, no observer of its
        ticks (``observed``: telemetry)."""
        f = v.flight
        if f.armed and f.source is not Source.PLAN:  # the loop asks every tick: first
            return False
        fs, plant = v.failsafes, v.plant
        a, em = fs.attitude, fs.estimate
        return (not observed and not v.realtime and isinstance(plant, ml.UdpLink)
                and plant.remote is not None and plant.tlog is None
                and all(p == plant.remote for p in plant.peers)
                and v.ticks > 0 and v.sample_after_send is None and v.assembler.empty()
                and f.have_state
                and not fs.crash.active and not fs.crash.disarm_on_ground
                and a.roll_since_s is None and a.pitch_since_s is None and not a.reported
                and em.imu_lost_since_s is None and em.gps_lost_since_s is None
                and em.grounded_since_s is None and not em.realigning
                and fs.plant.stale_since_wall_s is None
                and fs.fence.action == FailsafeAction.NONE)

    def run(self, v: Any, deadline_s: float, spin_s: float, fds: list[int],
            max_ticks: int = MAX_TICKS) -> FcBurstEnd | None:
        """Plain ticks of vehicle ``v`` until one is not, or wall time ``deadline_s``
        (monotonic), at most ``max_ticks``; ``fds``: every socket the loop waits on, the
        plant's first. None on a signed link (nothing read)."""
        self._set_in(v, deadline_s, spin_s, min(max_ticks, MAX_TICKS))
        pollfds = pollfds_of(fds)
        plant_addr = self._sockaddr(v.plant)

        def burst(seq: int, sysid: int, compid: int) -> tuple[int, int]:
            self.io[IO_SEQ] = seq
            why = self._call(v, pollfds, fds[0], plant_addr, sysid, compid)
            return why, (int(self.io[IO_SEQ]) - seq) % 256

        why = v.plant.framed_by(burst)
        if why is None:
            return None
        return self._ended(v, why)

    def _set_in(self, v: Any, deadline_s: float, spin_s: float, max_ticks: int) -> None:
        f, io, fl = v.flight, self.io, self.f
        io[:] = 0
        io[IO_STATE_T_US] = v.state_t_us
        io[IO_DEADLINE_NS] = int(deadline_s * 1e9)
        io[IO_SPIN_NS], io[IO_MAX_TICKS] = int(spin_s * 1e9), max_ticks
        io[IO_MAIN_MODE], io[IO_SUB_MODE] = int(f.mode[0]), int(f.mode[1])
        io[IO_EPOCH_US] = int(v.log.epoch_us)
        io[IO_OFFBOARD_UNTIL_NS] = _offboard_until_ns(f, v.registry.get("COM_OF_LOSS_T"))
        io[IO_ON_GROUND] = int(f.on_ground)  # as it is, until a tick is flown
        self.flown_x12[:] = v.truth_x12
        fl[F_T_S], fl[F_DT_S] = f.t_s, f.dt_s
        fl[F_COS_TILT_MIN] = v.failsafes.attitude.cos_tilt_min
        fl[F_NEXT_PROGRESS_S] = f.next_progress_s()
        fl[F_LANDING_AFTER_S] = f.landing_after_s
        fl[F_IDLE_A], fl[F_LOAD_A] = f.battery.idle_a, f.battery.load_a
        fl[F_OMEGA_MAX] = f.omega_max
        fl[F_LANDED_SINCE_S] = math.nan if f.landed_since is None else f.landed_since
        fl[F_DISARM_LAND_S] = v.registry.get("COM_DISARM_LAND")
        fl[F_IMU_LOSS_S] = v.registry.get("COM_IMU_LOSS_T")
        fl[F_GPS_LOSS_S] = v.registry.get("COM_POS_FS_DELAY")

    def _call(self, v: Any, pollfds: np.ndarray, fd: int, plant_addr: np.ndarray, sysid: int,
              compid: int) -> int:
        f, e, b = v.flight, v.estimation, v.flight.battery
        return int(fc_burst(
            pollfds, fd, plant_addr, self.inbuf, self.src, self.src_len, LAYOUT, self.scratch,
            self.values, self.ends, self.x12, self.flown_x12, self.xs, f.x, f.cfg, f.table, f.ref,
            self.ref_scratch, f.gains, f.cstate, f.out, b.state, e.meas, e.est, e.cfg, e.x12,
            e.book, BOOK_CONST, e.plane.geo, PlantStep.sensor_at, e.use_ekf, IMU_LAST_AT,
            self.act_buf, self.act_values, self.rec_buf, self.rec_values, RECORD_NAME_CODES,
            f.armed, sysid, compid, self.last_step, self.arena, self.io, self.f))

    def _ended(self, v: Any, why: int) -> FcBurstEnd:
        """Everything the Python path leaves set, as it would have left it."""
        io, ticks = self.io, int(self.io[IO_TICKS])
        stage = int(io[IO_STAGE]) if why == STOP_STAGE else 0
        flown = ticks + (1 if stage else 0)
        v.plant.count_burst(int(io[IO_PACKETS_IN]), int(io[IO_BYTES_IN]),
                            int(io[IO_PACKETS_OUT]), int(io[IO_BYTES_OUT]),
                            int(io[IO_SEND_ERRORS]), v.plant.remote)
        if flown:
            self._flown(v, ticks)
        foreign: list[tuple[Any, Any]] = []
        if why == STOP_FOREIGN:
            n = int(io[IO_N])
            foreign = v.plant.take_datagram(self.inbuf[:n].tobytes(), address_of(self.src))
        elif why == STOP_RECV_ERROR:
            v.plant.stats.socket_errors += 1
        elif stage:
            self._finish(v, stage)
        return FcBurstEnd(why, flown, foreign, bool(io[IO_GCS_READY]))

    def _flown(self, v: Any, ticks: int) -> None:
        """The scalars of the last tick flown, the log of the whole ticks."""
        f, io, fl = v.flight, self.io, self.f
        f.t_s, f.dt_s, f.on_ground = float(fl[F_T_S]), float(fl[F_DT_S]), bool(io[IO_ON_GROUND])
        since = float(fl[F_LANDED_SINCE_S])
        f.landed_since = None if math.isnan(since) else since
        v.state_t_us = int(io[IO_STATE_T_US])
        v.truth_x12 = self.flown_x12.copy()
        v.wall_s = float(io[IO_WALL_NS]) * 1e-9
        pm = v.failsafes.plant
        pm.last_state_wall_s, pm.lost_reported = v.wall_s, False
        v.estimation.samples += int(io[IO_SAMPLES])
        v.estimation.bad_messages += int(io[IO_BAD_SAMPLES])
        v.actuator_lockstep = True
        if io[IO_ACT_END] > 0:
            v.last_actuator = self.act_buf[:int(io[IO_ACT_END])].tobytes()
        v.ticks += ticks
        self._write_log(v, ticks)

    def _write_log(self, v: Any, ticks: int) -> None:
        """The whole ticks' records to the log, framed and stamped by the kernel as
        Vehicle.log_tick writes them; the last step's packets kept as it keeps them."""
        if not ticks:
            return
        v.log.write_records(self.arena[:int(self.io[IO_LOG_BYTES])].tobytes(),
                            int(self.io[IO_LOG_RECORDS]))
        v.state_bufs = StepPackets(self.last_step[:int(self.io[IO_LAST_STEP_N])].tobytes())

    def _finish(self, v: Any, stage: int) -> None:
        """The tick the burst stopped at ``stage``: Python's from where it stopped (flying
        the EKF, the filter has run: the tick as Vehicle.on_step goes on; a packet a kernel
        declined: Python's own packing)."""
        n = int(self.io[IO_N])
        step = PlantStep(self.inbuf[:n].tobytes(), int(self.io[IO_T_US]), self.x12.copy(),
                         self.values.copy(), step_has_fix.py_func(self.ends))
        if stage == STAGE_ESTIMATED:
            now = float(self.io[IO_WALL_NS]) * 1e-9
            v.fly_sampled_step(step, now)
            v.control_tick(now)
            return
        v.state_bufs = step.packets
        if stage == STAGE_CONTROLLED:
            if not v.estimation.use_ekf:  # flying the EKF the kernel took it before the tick
                v.sample_after_send = step
            v.finish_tick(Events())
        else:
            v.ticks += 1
            v.log_tick()

    def _sockaddr(self, plant: ml.UdpLink) -> np.ndarray:
        """The plant's address as the kernel sends to it (checked as every send is)."""
        remote = plant.remote
        assert remote is not None  # plain(): the link has the plant's address
        if self._plant is None or self._plant[0] != remote:
            self._plant = (remote, sockaddr_of(plant.checked_address(remote)))
        return self._plant[1]

    def warm_up(self, v: Any) -> None:
        """Load (or compile) the kernel as :meth:`run` calls it: on no socket it reads
        nothing, changes nothing and returns at once."""
        self.io[:] = 0
        self.io[IO_MAX_TICKS] = 1
        self._call(v, pollfds_of([-1]), -1, sockaddr_of(("127.0.0.1", 0)), 1, 1)
