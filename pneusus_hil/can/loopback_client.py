"""The client side of the loopback broker: python-can-remote's ``RemoteBus`` with a bounded
receive buffer and buffered reads.

A stock ``RemoteBus`` lets the kernel auto-tune its socket's receive buffer up to megabytes
(``net.ipv4.tcp_rmem``). A client that reads fast but not quite fast enough, such as the daemon
under a flood on an identifier it consumes, then finds a backlog of seconds of stale frames in
front of the newest one, hidden from the broker's bounded queue
(:mod:`pneusus_hil.can.loopback`), and works through it long after the flood ended. Here the
buffer is fixed at :data:`RECEIVE_BUFFER_BYTES` *before* the connection is made, so the TCP
window is negotiated with it (shrinking it on a connected socket wedged a connection whose
client never reads, in a test here). Frames are read in chunks (:class:`BufferedReading`, also
used by the broker): python-can-remote reads every frame with three or four ``recv`` calls.
Everything else is python-can-remote's: the same handshake, protocol and ``recv``/``send``.
"""

from __future__ import annotations

import base64
import os
import socket
import sys
from http.client import HTTPConnection
from typing import Any
from urllib.parse import urlparse

import can
from can_remote.client import RemoteBus, RemoteClientProtocol
from can_remote.websocket import WebSocket, WebsocketClosed, get_accept_key

RECEIVE_BUFFER_BYTES = 32768
"""Receive buffer of a loopback client (the kernel doubles it): about 1,300 frames of 25 bytes,
about 0.1 s of the daemon's own traffic."""

PROTOCOLS = ["can.binary+json.v1", "can.json.v1"]

READ_CHUNK_BYTES = 16384
"""Bytes asked of the socket at a time (about 650 frames)."""


class BufferedReading:
    """Mixin for python-can-remote's ``WebSocket``: reads the socket in chunks and unmasks a
    whole payload at once (its own reader makes a ``recv`` call per header, mask and payload
    and unmasks byte by byte in Python)."""

    socket: socket.socket

    def __init__(self, *arguments: Any, **options: Any) -> None:
        self._read_buffer = bytearray()
        super().__init__(*arguments, **options)

    def wait(self, timeout: float | None = None) -> bool:
        """True when a frame's bytes are buffered or the socket is readable."""
        return bool(self._read_buffer) or super().wait(timeout)  # type: ignore[misc]

    def _read_exactly(self, n: int) -> bytearray:
        buffer = self._read_buffer
        while len(buffer) < n:
            chunk = self.socket.recv(READ_CHUNK_BYTES)
            if not chunk:
                raise WebsocketClosed(1006, "Socket closed unexpectedly")
            buffer += chunk
        data = buffer[:n]
        del buffer[:n]
        return data

    def read_frame(self) -> tuple[int, bytearray]:
        """One WebSocket frame: its opcode and (unmasked) payload."""
        first, second = self._read_exactly(2)
        length = second & 0x7F
        if length == 126:
            length = int.from_bytes(self._read_exactly(2), "big")
        elif length == 127:
            length = int.from_bytes(self._read_exactly(8), "big")
        mask = bytes(self._read_exactly(4)) if second & 0x80 else b""
        data = self._read_exactly(length)
        if mask and length:
            key = (mask * (length // 4 + 1))[:length]
            data = bytearray((int.from_bytes(data, "little")
                              ^ int.from_bytes(key, "little")).to_bytes(length, "little"))
        return first & 0xF, data


class _BoundedWebSocket(BufferedReading, WebSocket):
    """A client WebSocket whose TCP socket is made here, its receive buffer set first, and
    whose frames are masked in one integer operation (python-can-remote draws the mask and
    XORs the payload byte by byte in Python: about 10 us per CAN frame sent)."""

    def send_frame(self, opcode: int, data: bytes | bytearray = b"") -> None:
        """One masked WebSocket frame (RFC 6455 5.2, as python-can-remote's)."""
        length = len(data)
        if length <= 125:
            header = bytes((opcode | 0x80, length | 0x80))
        elif length <= 65535:
            header = bytes((opcode | 0x80, 126 | 0x80)) + length.to_bytes(2, "big")
        else:
            header = bytes((opcode | 0x80, 127 | 0x80)) + length.to_bytes(8, "big")
        mask = os.urandom(4)
        masked = b""
        if length:
            key = (mask * (length // 4 + 1))[:length]
            masked = (int.from_bytes(data, "little")
                      ^ int.from_bytes(key, "little")).to_bytes(length, "little")
        with self._send_lock:
            if not self.closed:
                self.socket.sendall(header + mask + masked)

    def __init__(self, url: str, receive_buffer_bytes: int) -> None:
        self._receive_buffer_bytes = receive_buffer_bytes
        super().__init__(url, PROTOCOLS)

    def connect(self, protocols: list[str] | None, headers: dict[str, str] | None = None,
                ssl_context: Any = None) -> None:
        """python-can-remote's handshake over a socket connected here (ws:// only)."""
        address = urlparse(self.url, scheme="ws")
        if address.scheme != "ws" or address.hostname is None:
            raise can.CanInitializationError(f"a loopback broker URL is ws://host:port/, "
                                             f"got {self.url!r}")
        host, port = address.hostname, address.port or 80
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self._receive_buffer_bytes)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.connect((host, port))
            connection = HTTPConnection(address.netloc)
            connection.sock = sock  # http.client uses a socket that is already there
            key = base64.b64encode(os.urandom(16)).decode()
            connection.request("GET", address.path or "/", headers={
                "User-Agent": f"python-can/{can.__version__} ({sys.platform})",
                "Upgrade": "WebSocket", "Connection": "Upgrade", "Sec-WebSocket-Key": key,
                "Sec-WebSocket-Version": "13", "Sec-WebSocket-Protocol": ",".join(PROTOCOLS),
                **(headers or {}),
            })
            response = connection.getresponse()
            upgrade = (response.getheader("Upgrade") or "").lower()
            if (response.status != 101 or upgrade != "websocket"
                    or response.getheader("Sec-WebSocket-Accept") != get_accept_key(key)):
                raise can.CanInitializationError(
                    f"{self.url} did not accept the WebSocket upgrade (HTTP {response.status})")
            self.protocol = response.getheader("Sec-WebSocket-Protocol")
            if self.protocol not in PROTOCOLS:
                raise can.CanInitializationError(f"unsupported protocol {self.protocol!r}")
        except BaseException:
            sock.close()
            raise
        self.socket = sock


class LoopbackBus(RemoteBus):
    """A python-can ``remote`` bus on a loopback broker, with a bounded receive buffer.

    ``config`` goes to the broker in the bus request, as with ``RemoteBus``
    (``receive_own_messages``, ``can_filters``).
    """

    def __init__(self, channel: str, receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES,
                 **config: Any) -> None:
        websocket = _BoundedWebSocket(channel, receive_buffer_bytes)
        self.remote_protocol = RemoteClientProtocol(config, websocket)
        self.socket = websocket.socket
        self.channel_info = self.remote_protocol.channel_info
        self.channel = channel
        can.BusABC.__init__(self, channel)
