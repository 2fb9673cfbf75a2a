"""Addresses and sockets of the runtime, with errors for people.

>>> parse_addr("127.0.0.1:9000", "--listen")
('127.0.0.1', 9000)
>>> parse_addr("127.0.0.1", "--listen")
Traceback (most recent call last):
...
dualrate.errors.InputError: --listen: address: '127.0.0.1' is not HOST:PORT
"""

from __future__ import annotations

import errno
import socket

from dualrate.errors import InputError


def parse_addr(text: str, option: str) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(ipv4, port)``; the host must resolve to an IPv4 address."""
    host, sep, port_s = text.rpartition(":")
    if not sep or not host or not port_s.isdigit():
        raise InputError(option, "address", f"{text!r} is not HOST:PORT")
    port = int(port_s)
    if not 0 <= port <= 65535:
        raise InputError(option, "address", f"port {port} is out of range 0-65535")
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError):
        raise InputError(option, "address", f"host {host!r} does not resolve") from None
    return str(infos[0][4][0]), port


def bind_udp(addr: tuple[str, int], option: str, *, reuse_port: bool = False) -> socket.socket:
    """A UDP socket bound to ``addr``; :class:`InputError` if the port is in use.
    ``reuse_port``: bound with ``SO_REUSEPORT``, so that sockets of several processes
    share the port (the kernel spreads the datagrams over them)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    _big_buffers(sock)
    if reuse_port:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise InputError(option, "port", f"{addr[0]}:{addr[1]} is already in use") from None
        raise InputError(option, "address", f"{addr[0]}:{addr[1]}: {exc.strerror}") from None
    return sock


def _big_buffers(sock: socket.socket, size: int = 8 << 20) -> None:
    """Socket buffers of ``size`` bytes, beyond ``net.core.rmem_max`` where allowed.

    A server that stalls for some tens of milliseconds (another process, an interrupt)
    must not drop the datagrams that queue meanwhile: 8 MiB holds about a second at
    10,000 datagrams per second. ``SO_RCVBUFFORCE`` needs ``CAP_NET_ADMIN``; without it the
    kernel caps the plain option at its limit.
    """
    for force, plain in (
        (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF),
        (getattr(socket, "SO_SNDBUFFORCE", None), socket.SO_SNDBUF),
    ):
        try:
            if force is None:
                raise OSError
            sock.setsockopt(socket.SOL_SOCKET, force, size)
        except OSError:
            try:
                sock.setsockopt(socket.SOL_SOCKET, plain, size)
            except OSError:
                pass


def connect_udp(addr: tuple[str, int], option: str) -> socket.socket:
    """A UDP socket connected to ``addr`` (ICMP errors then surface as ``ECONNREFUSED``),
    with the same large buffers as :func:`bind_udp`: a flood of junk must not push the
    genuine packets out of its queue while the loop waits for a deadline."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    _big_buffers(sock)
    try:
        sock.connect(addr)
    except OSError as exc:
        sock.close()
        raise InputError(option, "address", f"{addr[0]}:{addr[1]}: {exc.strerror}") from None
    return sock


def free_port(host: str = "127.0.0.1") -> int:
    """A UDP port that was free a moment ago on ``host``."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])
