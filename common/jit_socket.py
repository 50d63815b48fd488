"""The socket calls a compiled lockstep loop makes (issue 23 item 1, docs/architecture.md
section 8): libc's ``recvfrom``, ``sendto``, ``poll``, ``clock_gettime`` and ``errno``
called from numba kernels by name.

A loop that returns to Python for every datagram pays the interpreter's glue around each
system call; one that stays compiled across ticks calls libc directly. The functions are
declared to LLVM by their C names and resolved in the process at load time (as numba
resolves its own runtime), so the kernels that call them are cached like any other (a
ctypes pointer would be an address baked into the code, which numba does not cache).

Only UDP on IPv4 (``UdpLink``'s sockets): an address is a ``sockaddr_in`` of SOCKADDR_BYTES
bytes in a uint8 array, built by :func:`sockaddr_of` and read back by :func:`address_of`.
"""

from __future__ import annotations

import socket
import struct
from typing import Any

import numpy as np
import numpy.typing as npt
from llvmlite import ir
from numba import types
from numba.core import cgutils as _cgutils
from numba.extending import intrinsic as _intrinsic

from common.jit import exact_function

SOCKADDR_BYTES = 16  # sizeof(struct sockaddr_in)
SOCKADDR_MATCH_BYTES = 8  # family, port and address: the rest is padding
MSG_DONTWAIT = 0x40  # Linux: this call only, whatever the socket's blocking mode
POLLIN = 0x1
CLOCK_MONOTONIC = 1  # Linux's id: the clock of Python's time.monotonic
EAGAIN = 11  # Linux: EWOULDBLOCK too
EINTR = 4

# numba's code generation helpers are untyped: used through Any.
cgutils: Any = _cgutils


def intrinsic(fn: Any) -> Any:
    """numba's @intrinsic: ``fn`` types a call and gives its code generator."""
    return _intrinsic(fn)


_I8P = ir.IntType(8).as_pointer()
_I16 = ir.IntType(16)
_I32 = ir.IntType(32)
_I64 = ir.IntType(64)


def _data(context: Any, builder: Any, ty: Any, value: Any) -> Any:
    """An array argument's data pointer, as ``void *``."""
    return builder.bitcast(context.make_array(ty)(context, builder, value).data, _I8P)


def _libc(builder: Any, name: str, ret: Any, args: list[Any]) -> Any:
    return cgutils.get_or_insert_function(builder.module, ir.FunctionType(ret, args), name)


@intrinsic
def _recvfrom(typingctx: Any, fd: Any, buf: Any, addr: Any, addr_len: Any) -> Any:
    """recvfrom(fd, buf, len(buf), MSG_DONTWAIT, addr, addr_len): bytes read, or -1."""
    sig = types.int64(fd, buf, addr, addr_len)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ty = signature.args
        fn = _libc(builder, "recvfrom", _I64, [_I32, _I8P, _I64, _I32, _I8P, _I8P])
        size = context.make_array(ty[1])(context, builder, args[1]).nitems
        return builder.call(fn, [builder.trunc(args[0], _I32),
                                 _data(context, builder, ty[1], args[1]), size,
                                 ir.Constant(_I32, MSG_DONTWAIT),
                                 _data(context, builder, ty[2], args[2]),
                                 _data(context, builder, ty[3], args[3])])
    return sig, codegen


@intrinsic
def _sendto(typingctx: Any, fd: Any, buf: Any, n: Any, addr: Any) -> Any:
    """sendto(fd, buf, n, MSG_DONTWAIT, addr, SOCKADDR_BYTES): bytes sent, or -1."""
    sig = types.int64(fd, buf, n, addr)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ty = signature.args
        fn = _libc(builder, "sendto", _I64, [_I32, _I8P, _I64, _I32, _I8P, _I32])
        return builder.call(fn, [builder.trunc(args[0], _I32),
                                 _data(context, builder, ty[1], args[1]), args[2],
                                 ir.Constant(_I32, MSG_DONTWAIT),
                                 _data(context, builder, ty[3], args[3]),
                                 ir.Constant(_I32, SOCKADDR_BYTES)])
    return sig, codegen


@intrinsic
def _poll_in(typingctx: Any, fd: Any, timeout_ms: Any) -> Any:
    """poll() of one descriptor for input: 1 ready, 0 timed out, -1 an error (EINTR)."""
    sig = types.int64(fd, timeout_ms)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        pollfd = ir.LiteralStructType([_I32, _I16, _I16])  # fd, events, revents
        slot = cgutils.alloca_once(builder, pollfd)
        builder.store(ir.Constant.literal_struct([ir.Constant(_I32, 0), ir.Constant(_I16, POLLIN),
                                                  ir.Constant(_I16, 0)]), slot)
        builder.store(builder.trunc(args[0], _I32), cgutils.gep_inbounds(builder, slot, 0, 0))
        fn = _libc(builder, "poll", _I32, [pollfd.as_pointer(), _I64, _I32])
        got = builder.call(fn, [slot, ir.Constant(_I64, 1), builder.trunc(args[1], _I32)])
        return builder.sext(got, _I64)
    return sig, codegen


@intrinsic
def _poll(typingctx: Any, pollfds: Any, n: Any, timeout_ms: Any) -> Any:
    """poll(pollfds, n, timeout_ms) on an int32 array of struct pollfd (POLLFD_INTS each)."""
    sig = types.int64(pollfds, n, timeout_ms)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = _libc(builder, "poll", _I32, [_I8P, _I64, _I32])
        got = builder.call(fn, [_data(context, builder, signature.args[0], args[0]), args[1],
                                builder.trunc(args[2], _I32)])
        return builder.sext(got, _I64)
    return sig, codegen


@intrinsic
def _monotonic_ns(typingctx: Any) -> Any:
    """clock_gettime(CLOCK_MONOTONIC) in ns: time.monotonic's clock."""
    sig = types.int64()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        timespec = ir.LiteralStructType([_I64, _I64])
        slot = cgutils.alloca_once(builder, timespec)
        fn = _libc(builder, "clock_gettime", _I32, [_I32, timespec.as_pointer()])
        builder.call(fn, [ir.Constant(_I32, CLOCK_MONOTONIC), slot])
        sec = builder.load(cgutils.gep_inbounds(builder, slot, 0, 0))
        nsec = builder.load(cgutils.gep_inbounds(builder, slot, 0, 1))
        return builder.add(builder.mul(sec, ir.Constant(_I64, 1_000_000_000)), nsec)
    return sig, codegen


@intrinsic
def _errno(typingctx: Any) -> Any:
    """The calling thread's errno (glibc's __errno_location)."""
    sig = types.int64()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = _libc(builder, "__errno_location", _I32.as_pointer(), [])
        return builder.sext(builder.load(builder.call(fn, [])), _I64)
    return sig, codegen


@exact_function
def recv_from(fd: int, buf: Any, addr: Any, addr_len: Any) -> int:
    """One datagram into ``buf`` if one is waiting, its sender's sockaddr into ``addr``:
    its length, or -errno (-EAGAIN: none waiting)."""
    addr_len[0] = SOCKADDR_BYTES
    n = _recvfrom(fd, buf, addr, addr_len)
    return int(n) if n >= 0 else -int(_errno())


@exact_function
def send_to(fd: int, buf: Any, n: int, addr: Any) -> int:
    """``buf[:n]`` as one datagram to sockaddr ``addr``: n, or -errno."""
    got = _sendto(fd, buf, n, addr)
    return int(got) if got >= 0 else -int(_errno())


@exact_function
def wait_readable(fd: int, timeout_ns: int) -> int:
    """Sleep until ``fd`` has input or ``timeout_ns`` has passed (rounded up to whole ms, as
    poll counts): 1 ready, 0 timed out, -errno (-EINTR: a signal came)."""
    ms = (timeout_ns + 999_999) // 1_000_000
    got = _poll_in(fd, ms if ms > 0 else 0)
    return int(got) if got >= 0 else -int(_errno())


POLLFD_INTS = 2  # struct pollfd as int32s: fd; events | revents << 16 (little-endian)


def pollfds_of(fds: list[int]) -> npt.NDArray[np.int32]:
    """The struct pollfd array of :func:`wait_any_readable` for these descriptors."""
    out = np.zeros(POLLFD_INTS * len(fds), dtype=np.int32)
    out[0::POLLFD_INTS] = fds
    return out


@exact_function
def wait_any_readable(pollfds: Any, timeout_ns: int) -> int:
    """Sleep until one of the descriptors of ``pollfds`` (:func:`pollfds_of`) has input or
    ``timeout_ns`` has passed (whole ms, rounded up): the index of the first ready, -1
    timed out, or -errno - 1 (a signal: -EINTR - 1)."""
    n = pollfds.size // POLLFD_INTS
    for i in range(n):
        pollfds[POLLFD_INTS * i + 1] = POLLIN  # events; revents cleared
    ms = (timeout_ns + 999_999) // 1_000_000
    got = _poll(pollfds, n, ms if ms > 0 else 0)
    if got < 0:
        return -int(_errno()) - 1
    for i in range(n):
        if (pollfds[POLLFD_INTS * i + 1] >> 16) & 0xFFFF:
            return i
    return -1


@exact_function
def monotonic_ns() -> int:
    """Now on time.monotonic's clock, ns."""
    return int(_monotonic_ns())


@exact_function
def same_address(a: Any, b: Any) -> bool:
    """Two sockaddr_in of one host and port (the padding aside)."""
    for i in range(SOCKADDR_MATCH_BYTES):
        if a[i] != b[i]:
            return False
    return True


def sockaddr_of(addr: tuple[str, int]) -> npt.NDArray[np.uint8]:
    """The sockaddr_in of an IPv4 (host, port), as the kernels take it."""
    host, port = addr
    raw = struct.pack("<H", socket.AF_INET) + struct.pack(">H", port) + \
        socket.inet_aton(host)
    return np.frombuffer(raw.ljust(SOCKADDR_BYTES, b"\0"), dtype=np.uint8).copy()


def address_of(sockaddr: npt.NDArray[np.uint8]) -> tuple[str, int]:
    """The (host, port) of a sockaddr_in, as Python's socket gives it."""
    raw = sockaddr.tobytes()
    return socket.inet_ntoa(raw[4:8]), struct.unpack(">H", raw[2:4])[0]
