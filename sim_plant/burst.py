"""The plant's lockstep loop in compiled code while its ticks are plain (issue 23 item 1,
docs/architecture.md section 8): wait for the FC's answer on the socket, take its rotor
commands, step, frame the next state and send it, tick after tick, in one call that
returns to Python only for what is not a plain tick.

A plain tick is the one :func:`sim_plant.plant._lockstep` would run for a datagram from
the FC's address that is exactly one unsigned HIL_ACTUATOR_CONTROLS answering the state
just sent: the same kernels in the same order (``rotor_commands_into``, ``wind_step``,
``step_and_frame``), so the same numbers and bytes. Everything else ends the burst and
Python does it as before:

- STOP_FOREIGN: any other datagram (a ground station's command, a stale answer, a hello
  from a new FC), handed to the link as read (``UdpLink.take_datagram``);
- STOP_WAIT: no datagram within the wait (a resend is due), or a signal came;
- STOP_STEP: the step's kernel framed nothing (a crash, a declined value);
- STOP_FRAMED: the next state framed and not sent (the burst's tick budget, which bounds
  the time between Python's looks at its stop flag; the end of the flight; the time the
  plant is to hold at).

Only while nothing needs Python every tick: an unsigned UDP link with no packet log, no
crash, fault or NaN injection, not paused, unpaced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common import mavlink as link
from common.hil import (
    ARMED_MODE_FLAG,
    N_ACTUATOR_VALUES,
    parse_actuator_into,
    step_packets_framed,
)
from common.jit import exact_kernel
from common.jit_socket import (
    EAGAIN,
    EINTR,
    SOCKADDR_BYTES,
    address_of,
    monotonic_ns,
    recv_from,
    same_address,
    send_to,
    sockaddr_of,
    wait_readable,
)
from common.mavlink.compiled import LAYOUT, PACKET_MAX
from common.measurements import M_UPDATED, UPD_GPS
from sim_plant.params import D_WIND
from sim_plant.step import rotor_commands_into, step_and_frame
from sim_plant.wind import wind_step

# The plant (sim_plant.plant.Plant, whose module imports this one): its state arrays.
Plant = Any

# Why a burst ended (module docstring).
STOP_FOREIGN = 0
STOP_WAIT = 1
STOP_STEP = 2
STOP_FRAMED = 3
STOP_RECV_ERROR = 4  # recvfrom failed (an ICMP error): counted, as the link counts it

# The burst's int64 slots: what it is given (in) and what it leaves (out).
IO_K = 0  # in/out: physics steps done (Plant.k)
IO_SEQ = 1  # in/out: the link's next MAVLink sequence number
IO_TICKS = 2  # out: answers taken
IO_BYTES_IN = 3  # out: their bytes
IO_PACKETS_OUT = 4  # out: states sent
IO_BYTES_OUT = 5  # out: their bytes
IO_SEND_ERRORS = 6  # out: sends that failed
IO_N = 7  # out: the last datagram's length (STOP_FOREIGN), or -errno
IO_END = 8  # out: the last step's end code (sim_plant.step)
IO_SENT_NS = 9  # in/out: when the state now waiting for its answer was sent (monotonic)
IO_MAX_TICKS = 10  # in: the tick budget
IO_SPIN_NS = 11  # in: poll this long for an answer before sleeping
IO_WAIT_NS = 12  # in: wait this long for an answer in all (from IO_SENT_NS)
IO_HOLD_US = 13  # in: Plant.hold_at_us (us): a state at or after it is Python's to send
N_IO = 14

MAX_TICKS = 500
"""A burst's tick budget: Python looks at its stop flag at least this often."""

NO_HOLD_US = np.iinfo(np.int64).max
_A_TIME, _A_CONTROLS, _A_MODE = 0, 2, 18  # HIL_ACTUATOR_CONTROLS' values (common.hil)


@exact_kernel
def _next_datagram(fd: int, inbuf: Any, src: Any, src_len: Any, io: Any) -> int:
    """The next datagram into ``inbuf``, waited for from IO_SENT_NS: poll the socket for
    IO_SPIN_NS, then sleep in poll() up to IO_WAIT_NS. Its length, or -errno (-EAGAIN: none
    came in time)."""
    while True:  # bounded by the wait's deadline
        n = recv_from(fd, inbuf, src, src_len)
        if n != -EAGAIN:
            return int(n)
        waited = monotonic_ns() - io[IO_SENT_NS]
        if waited >= io[IO_WAIT_NS]:
            return -EAGAIN
        if waited >= io[IO_SPIN_NS]:
            got = wait_readable(fd, io[IO_WAIT_NS] - waited)
            if got <= 0:
                return -EAGAIN if got == 0 else int(got)


@exact_kernel
def _answer_taken(inbuf: Any, n: int, src: Any, fc_addr: Any, layout: Any, scratch: Any,
                  values: Any, t_us: int, omega_max: float, omega: Any) -> bool:
    """The datagram is the FC's plain answer to the state at ``t_us``: its rotor commands
    into ``omega`` (as Plant.command takes them) and True; else nothing changed."""
    if not same_address(src, fc_addr) or \
            parse_actuator_into(inbuf, n, layout, scratch, values) < 0 or \
            values[_A_TIME] != float(t_us):  # time_usec == t_us, both below 2**53
        return False
    armed = (int(values[_A_MODE]) & ARMED_MODE_FLAG) != 0
    rotor_commands_into(values[_A_CONTROLS], values[_A_CONTROLS + 1], values[_A_CONTROLS + 2],
                        values[_A_CONTROLS + 3], armed, omega_max, omega)
    return True


@exact_kernel
def lockstep_burst(fd: int, fc_addr: Any, inbuf: Any, src: Any, src_len: Any, layout: Any,
                   scratch: Any, values: Any, omega_max: float, x: Any, x_prev: Any,
                   omega: Any, steps: int, dt_s: float, dt_us: int, p: Any, dist: Any,
                   work: Any, windy: bool, wind: Any, wstate: Any, wrng: Any,
                   accel_scratch: Any, accel: Any, home_alt_m: float, prof: Any, ss: Any,
                   rng: Any, meas: Any, out: Any, geo: Any, fix: Any, exact: bool,
                   sensor_last: bool, sysid: int, compid: int, step_values: Any,
                   max_sim_s: float, io: Any) -> int:
    """Lockstep ticks from the answer to the state sent at IO_SENT_NS on, sending each next
    state, until one is not plain (module docstring): why it stopped (STOP_*)."""
    end = 0
    for tick in range(io[IO_MAX_TICKS]):
        if tick > 0:  # the last tick's state, framed into ``out``
            if send_to(fd, out, end, fc_addr) < 0:
                io[IO_SEND_ERRORS] += 1
            else:
                io[IO_PACKETS_OUT] += 1
                io[IO_BYTES_OUT] += end
            io[IO_SENT_NS] = monotonic_ns()
        n = _next_datagram(fd, inbuf, src, src_len, io)
        io[IO_N] = n
        if n < 0:
            return STOP_WAIT if n == -EAGAIN or n == -EINTR else STOP_RECV_ERROR
        k = io[IO_K]
        if not _answer_taken(inbuf, n, src, fc_addr, layout, scratch, values, k * dt_us,
                             omega_max, omega):
            return STOP_FOREIGN
        io[IO_TICKS] += 1
        io[IO_BYTES_IN] += n
        t0_s = k * dt_s  # Plant._start_step
        k += steps
        io[IO_K] = k
        if windy:
            wind_step(wind, wstate, wrng, dist[D_WIND:D_WIND + 3])
        t_us = k * dt_us
        end = step_and_frame(x, x_prev, omega, t0_s, steps, dt_s, p, dist, work, t_us * 1e-6,
                             accel_scratch, accel, home_alt_m, prof, ss, rng, meas, out, layout,
                             t_us, geo, fix, exact, sensor_last, io[IO_SEQ], sysid, compid,
                             step_values)
        io[IO_END] = end
        if end < 0:
            return STOP_STEP
        with_gps = (int(meas[M_UPDATED]) & UPD_GPS) != 0
        io[IO_SEQ] = (io[IO_SEQ] + step_packets_framed(exact, with_gps)) % 256
        if k * dt_s > max_sim_s or t_us >= io[IO_HOLD_US]:  # the flight's end, or the hold
            return STOP_FRAMED
    return STOP_FRAMED


@dataclass(slots=True)
class BurstEnd:
    """How a burst ended: ``why`` (STOP_*), the answers it took, the next state's datagram
    when its last step framed one (STOP_FRAMED; after STOP_STEP, Plant.finish_step's), the
    messages of a datagram it read and did not take, and when the state now waiting for an
    answer was sent (monotonic s)."""

    why: int
    ticks: int
    framed: bytes | None
    foreign: list[tuple[Any, Any]]
    sent_s: float


class LockstepBurst:
    """The buffers of :func:`lockstep_burst` for one plant and link, and its call."""

    def __init__(self, spin_s: float, wait_s: float) -> None:
        self.inbuf = np.zeros(65535, dtype=np.uint8)  # as UdpLink's recvfrom reads
        self.src = np.zeros(SOCKADDR_BYTES, dtype=np.uint8)
        self.src_len = np.zeros(1, dtype=np.int32)
        self.scratch = np.zeros(PACKET_MAX, dtype=np.uint8)
        self.values = np.empty(N_ACTUATOR_VALUES)
        self.io = np.zeros(N_IO, dtype=np.int64)
        self.spin_ns, self.wait_ns = int(spin_s * 1e9), int(wait_s * 1e9)
        self._fc: tuple[tuple[str, int], np.ndarray] | None = None

    @staticmethod
    def plain(plant: Plant, sock: Any, paced: bool) -> bool:
        """Nothing needs Python every tick (module docstring)."""
        return (isinstance(sock, link.UdpLink) and sock.tlog is None and not paced
                and plant.crash is None and not plant.faults and plant.inject_nan_at_us is None
                and not plant.paused)

    def run(self, plant: Plant, sock: link.UdpLink, fc_addr: tuple[str, int], sent_s: float,
            max_sim_s: float) -> BurstEnd | None:
        """Ticks from the answer to the state sent to ``fc_addr`` at ``sent_s`` on; None on
        a signed link (nothing read)."""
        io = self.io
        io[:] = 0
        io[IO_K], io[IO_SENT_NS] = plant.k, int(sent_s * 1e9)
        io[IO_MAX_TICKS], io[IO_SPIN_NS], io[IO_WAIT_NS] = MAX_TICKS, self.spin_ns, self.wait_ns
        io[IO_HOLD_US] = NO_HOLD_US if plant.hold_at_us is None else plant.hold_at_us
        fc = self._sockaddr(sock, fc_addr)

        def burst(seq: int, sysid: int, compid: int) -> tuple[int, int]:
            io[IO_SEQ] = seq
            why = self._call(plant, sock.fileno(), fc, sysid, compid, max_sim_s)
            return why, (int(io[IO_SEQ]) - seq) % 256

        why = sock.framed_by(burst)
        if why is None:
            return None
        plant.k = int(io[IO_K])
        return self._ended(why, plant, sock, fc_addr)

    def _ended(self, why: int, plant: Plant, sock: link.UdpLink, fc_addr: tuple[str, int]
               ) -> BurstEnd:
        """The link's counters as its own calls would have left them, and the end told."""
        io, ticks = self.io, int(self.io[IO_TICKS])
        sock.count_burst(ticks, int(io[IO_BYTES_IN]), int(io[IO_PACKETS_OUT]),
                         int(io[IO_BYTES_OUT]), int(io[IO_SEND_ERRORS]), fc_addr)
        framed: bytes | None = None
        foreign: list[tuple[Any, Any]] = []
        if why in (STOP_FRAMED, STOP_STEP):
            framed = plant.finish_step(int(io[IO_END]))
        elif why == STOP_FOREIGN:
            n = int(io[IO_N])
            foreign = sock.take_datagram(self.inbuf[:n].tobytes(), address_of(self.src))
        elif why == STOP_RECV_ERROR:
            sock.stats.socket_errors += 1
        return BurstEnd(why, ticks, framed, foreign, float(io[IO_SENT_NS]) * 1e-9)

    def _call(self, plant: Plant, fd: int, fc: np.ndarray, sysid: int, compid: int,
              max_sim_s: float) -> int:
        return int(lockstep_burst(
            fd, fc, self.inbuf, self.src, self.src_len, LAYOUT, self.scratch, self.values,
            plant.omega_max, plant.x, plant.x_prev, plant.omega, plant.steps, plant.dt,
            plant.dt_us, plant.p, plant.dist, plant.work, plant.windy, plant.wind,
            plant.wstate, plant.wrng, plant.accel_scratch, plant.accel, plant.home_alt_m,
            plant.prof, plant.sstate, plant.srng, plant.meas, plant.step_buf, plant.plane.geo,
            plant.fix_values, plant.exact, plant.sensor_last, sysid, compid, plant.step_values,
            max_sim_s, self.io))

    def warm_up(self, plant: Plant) -> None:
        """Load (or compile) the kernel as :meth:`run` calls it: on no socket (descriptor
        -1) it reads nothing, changes nothing and returns at once."""
        self.io[:] = 0
        self.io[IO_MAX_TICKS] = 1
        self._call(plant, -1, sockaddr_of(("127.0.0.1", 0)), 1, 1, 0.0)

    def _sockaddr(self, sock: link.UdpLink, fc_addr: tuple[str, int]) -> np.ndarray:
        """The FC's address as the kernel sends to it (checked as every send is)."""
        if self._fc is None or self._fc[0] != fc_addr:
            self._fc = (fc_addr, sockaddr_of(sock.checked_address(fc_addr)))
        return self._fc[1]
