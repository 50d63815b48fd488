"""The socket calls compiled loops make (common.jit_socket), on real UDP sockets on
127.0.0.1: what each returns, the bytes and the sender's address, the waits' bounds."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest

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
    wait_readable,
)

EBADF = 9


@pytest.fixture
def pair() -> Iterator[tuple[socket.socket, socket.socket]]:
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
    a.setblocking(False)
    yield a, b
    a.close()
    b.close()


def buffers(size: int = 65535) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.zeros(size, dtype=np.uint8), np.zeros(SOCKADDR_BYTES, dtype=np.uint8),
            np.zeros(1, dtype=np.int32))


def test_a_datagram_and_its_sender_come_through(pair: tuple[socket.socket, socket.socket]
                                                ) -> None:
    a, b = pair
    buf, src, src_len = buffers()
    assert recv_from(a.fileno(), buf, src, src_len) == -EAGAIN  # nothing waiting
    b.sendto(b"\x00\xfdstate", a.getsockname())
    assert wait_readable(a.fileno(), 1_000_000_000) == 1
    n = recv_from(a.fileno(), buf, src, src_len)
    assert n == 7 and bytes(buf[:n]) == b"\x00\xfdstate"
    assert address_of(src) == b.getsockname() and src_len[0] == SOCKADDR_BYTES
    assert same_address(src, sockaddr_of(b.getsockname()))
    assert not same_address(src, sockaddr_of(a.getsockname()))
    out = np.frombuffer(b"answer and more", dtype=np.uint8).copy()
    assert send_to(a.fileno(), out, 6, sockaddr_of(b.getsockname())) == 6
    b.settimeout(1.0)
    assert b.recvfrom(100) == (b"answer", a.getsockname())


def test_a_datagram_longer_than_the_buffer_is_cut_as_recvfrom_cuts_it(
        pair: tuple[socket.socket, socket.socket]) -> None:
    a, b = pair
    buf, src, src_len = buffers(4)
    b.sendto(b"0123456789", a.getsockname())
    assert wait_readable(a.fileno(), 1_000_000_000) == 1
    assert recv_from(a.fileno(), buf, src, src_len) == 4 and bytes(buf) == b"0123"
    assert recv_from(a.fileno(), buf, src, src_len) == -EAGAIN  # the rest is gone


def test_errors_come_back_as_minus_errno() -> None:
    buf, src, src_len = buffers(16)
    assert recv_from(-1, buf, src, src_len) == -EBADF
    assert send_to(-1, buf, 4, sockaddr_of(("127.0.0.1", 9))) == -EBADF
    assert wait_readable(-1, 0) == 0  # poll() skips a negative descriptor: never ready


def test_the_wait_ends_at_its_timeout_on_the_monotonic_clock(
        pair: tuple[socket.socket, socket.socket]) -> None:
    a, _ = pair
    t0_ns, t0_s = monotonic_ns(), time.monotonic()
    assert abs(t0_ns * 1e-9 - t0_s) < 0.01  # time.monotonic's clock
    assert wait_readable(a.fileno(), 30_000_000) == 0
    waited_s = (monotonic_ns() - t0_ns) * 1e-9
    assert 0.029 <= waited_s < 1.0


def test_addresses_round_trip() -> None:
    for addr in (("127.0.0.1", 4560), ("127.3.2.1", 65535), ("127.0.0.1", 0)):
        raw = sockaddr_of(addr)
        assert raw.size == SOCKADDR_BYTES and address_of(raw) == addr


def test_the_wait_on_several_says_which_is_ready(pair: tuple[socket.socket, socket.socket]
                                                 ) -> None:
    a, b = pair
    fds = pollfds_of([a.fileno(), b.fileno()])
    assert wait_any_readable(fds, 10_000_000) == -1  # neither, after 10 ms
    a.sendto(b"to b", b.getsockname())
    assert wait_any_readable(fds, 1_000_000_000) == 1
    b.sendto(b"to a", a.getsockname())
    assert wait_any_readable(fds, 1_000_000_000) == 0  # both now: the first is said
