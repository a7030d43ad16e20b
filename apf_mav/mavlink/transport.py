"""Byte links to an autopilot: UDP, TCP and serial, named by pymavlink's connection URLs.

``--connect`` takes the URLs people already use with pymavlink and MAVProxy:

* ``udpin:HOST:PORT`` (also ``udp:HOST:PORT`` and a bare ``HOST:PORT``): listen there, as beside
  ArduPlane SITL (``udpin:0.0.0.0:14550``); answer the addresses the vehicle's packets came from;
* ``udpout:HOST:PORT``: send there from an ephemeral port, take whatever comes back;
* ``tcp:HOST:PORT``: connect there (ArduPilot SITL's ``tcp:127.0.0.1:5760``); ``tcpin:HOST:PORT``:
  listen and serve the first client;
* a serial device, ``/dev/ttyUSB0,57600`` (also ``COM3,57600``; default 115200 baud), through pyserial.

A transport only moves bytes: :meth:`Transport.read` returns what is waiting as ``(data,
sender)`` chunks (one UDP datagram each, so the caller parses each on its own; any slice of a
stream for TCP and serial) and :meth:`Transport.send` sends to the peer(s). Nothing here parses
MAVLink; :mod:`apf_mav.drivers.bridge` does, through :mod:`apf_mav.mavlink.dialect`.
"""

from __future__ import annotations

import contextlib
import socket
from typing import Any

from ..errors import InputError

Address = tuple[str, int]
RECV_BUFFER_BYTES = 1 << 22  # room for bursts: a flood must not push the vehicle's telemetry out
MAX_DATAGRAM = 65535


class Transport:
    """A byte link; ``datagrams``: each chunk :meth:`read` returns is a whole UDP datagram."""

    datagrams = False
    url = ""

    def fileno(self) -> int:
        raise NotImplementedError

    def read(self, max_chunks: int) -> list[tuple[bytes, Address | None]]:
        """What is waiting now (at most ``max_chunks`` chunks), without blocking."""
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def answer(self, addr: Address | None) -> None:
        """Send to ``addr`` from now on too (a UDP listener learns its peers from good packets)."""

    def close(self) -> None:
        raise NotImplementedError


class UdpTransport(Transport):
    """``udpin`` (listen, answer the peers :meth:`answer` names) or ``udpout`` (send to one address)."""

    datagrams = True

    def __init__(self, url: str, host: str, port: int, *, listen: bool) -> None:
        self.url = url
        self.listen = listen
        self.peers: list[Address] = []
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
        try:
            if listen:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((host, port))
            else:
                self.peers = [(socket.gethostbyname(host), port)]
        except OSError as exc:
            self.sock.close()
            raise InputError("--connect", f"cannot open {url!r}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self, max_chunks: int) -> list[tuple[bytes, Address | None]]:
        out: list[tuple[bytes, Address | None]] = []
        recvfrom = self.sock.recvfrom
        for _ in range(max_chunks):
            try:
                data, addr = recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # an ICMP error from an earlier send: nobody there yet
                continue
            out.append((data, addr))
        return out

    def answer(self, addr: Address | None) -> None:
        if self.listen and addr is not None and addr not in self.peers:
            self.peers.append(addr)

    def send(self, data: bytes) -> None:
        for addr in self.peers:
            with contextlib.suppress(OSError):  # nobody listening (yet): UDP carries on
                self.sock.sendto(data, addr)

    def close(self) -> None:
        self.sock.close()


class TcpTransport(Transport):
    """``tcp:HOST:PORT`` (connect) or ``tcpin:HOST:PORT`` (serve the first client that connects)."""

    def __init__(self, url: str, host: str, port: int, *, listen: bool, connect_timeout_s: float = 10.0) -> None:
        self.url = url
        self._server: socket.socket | None = None
        self.sock: socket.socket | None = None
        try:
            if listen:
                srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                srv.bind((host, port))
                srv.listen(1)
                srv.setblocking(False)
                self._server = srv
            else:
                self.sock = socket.create_connection((host, port), timeout=connect_timeout_s)
                self.sock.setblocking(False)
                self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError as exc:
            raise InputError("--connect", f"cannot open {url!r}: {exc.strerror or exc}") from None

    def fileno(self) -> int:
        s = self.sock if self.sock is not None else self._server
        assert s is not None
        return s.fileno()

    def read(self, max_chunks: int) -> list[tuple[bytes, Address | None]]:
        if self.sock is None:
            assert self._server is not None
            try:
                self.sock, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return []
            self.sock.setblocking(False)
        out: list[tuple[bytes, Address | None]] = []
        for _ in range(max_chunks):
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not data:  # the peer closed: nothing more will come
                break
            out.append((data, None))
        return out

    def send(self, data: bytes) -> None:
        if self.sock is not None:
            with contextlib.suppress(OSError):
                self.sock.sendall(data)

    def close(self) -> None:
        for s in (self.sock, self._server):
            if s is not None:
                s.close()


class SerialTransport(Transport):
    """A serial port (``DEVICE[,BAUD]``) through pyserial."""

    def __init__(self, url: str, device: str, baud: int) -> None:
        self.url = url
        try:
            import serial
        except ImportError:
            raise InputError("--connect", f"{url!r}: serial links need pyserial (pip install pyserial)") from None
        try:
            self.port: Any = serial.Serial(device, baud, timeout=0, write_timeout=0.1)
        except (OSError, ValueError, serial.SerialException) as exc:
            raise InputError("--connect", f"cannot open {url!r}: {exc}") from None

    def fileno(self) -> int:
        return int(self.port.fileno())

    def read(self, max_chunks: int) -> list[tuple[bytes, Address | None]]:
        try:
            data = self.port.read(self.port.in_waiting or 1)
        except OSError:
            return []
        return [(bytes(data), None)] if data else []

    def send(self, data: bytes) -> None:
        with contextlib.suppress(OSError, Exception):  # a write timeout must not stop the loop
            self.port.write(data)

    def close(self) -> None:
        self.port.close()


def _host_port(url: str, rest: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError("--connect", f"expected HOST:PORT in {url!r}")
    return ("127.0.0.1" if host == "localhost" else host), int(port)


def open_transport(url: str) -> Transport:
    """The transport a pymavlink-style URL names (see the module docs); a wrong URL is one line."""
    scheme, sep, rest = url.partition(":")
    scheme = scheme.lower() if sep else ""
    if scheme in ("udpin", "udp"):
        return UdpTransport(url, *_host_port(url, rest), listen=True)
    if scheme == "udpout":
        return UdpTransport(url, *_host_port(url, rest), listen=False)
    if scheme in ("tcp", "tcpin"):
        return TcpTransport(url, *_host_port(url, rest), listen=scheme == "tcpin")
    if url.startswith("/") or url.upper().startswith("COM"):
        device, _, baud = url.partition(",")
        if baud and not baud.isdigit():
            raise InputError("--connect", f"baud rate must be a number, got {baud!r} in {url!r}")
        return SerialTransport(url, device, int(baud) if baud else 115200)
    if sep and rest.isdigit():  # a bare HOST:PORT listens, as pymavlink's does
        return UdpTransport(url, *_host_port(url, url), listen=True)
    raise InputError("--connect", f"unknown connection {url!r}: expected udpin:, udpout:, tcp:, tcpin: or a device")
