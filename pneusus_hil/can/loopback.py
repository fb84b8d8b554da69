"""The loopback CAN broker: the embedded default bus for several processes without root.

A python-can-remote server (its HTTP/WebSocket front end and wire protocol, so every client is
an ordinary python-can ``remote`` bus: ``TransportConfig(interface="loopback")``) listening on a
loopback address only. A frame sent by one client reaches every other client (not the sender
unless it asked for ``receive_own_messages``). Measured here: about 0.1 ms median one-way
latency, 0.2 ms p99.

What it does differently from python-can-remote's own server, which gives each client a
python-can ``virtual`` bus with an unbounded queue and applies the client's filters only when
its sender thread takes a frame out of that queue:

* **filters at the source**: a client's ``can_filters`` (sent in its bus request, see
  :mod:`pneusus_hil.can.transport`) are applied when a frame is published, before it is
  queued, so a flood on identifiers a client does not consume costs it nothing;
* **a bounded queue per client** (:data:`DEFAULT_QUEUE_FRAMES`): when a client does not keep up,
  the oldest queued frame is dropped and counted (a ring buffer: the client sees the newest
  frames, its latency stays bounded, the broker's memory does not grow);
* **buffered reads** (:class:`~pneusus_hil.can.loopback_client.BufferedReading`: one
  ``recv`` for many frames, whole payloads unmasked at once);
* **small socket buffers** (:data:`SEND_BUFFER_BYTES`, :data:`RECEIVE_BUFFER_BYTES` on the
  listening socket, and the client's receive buffer, set before it connects:
  :mod:`pneusus_hil.can.loopback_client`), so that a slow client's backlog stays in the queue,
  where it is bounded, rather than in the kernel;
* **optionally, the wire's frame rate per sender** (``max_frames_per_s``; e.g.
  :func:`frame_capacity_per_s` of 500 kbit/s is 4,504 frames/s): a client that sends faster
  is not read until it is back within the rate, so a flooding client is held back by TCP
  instead of taking the broker's CPU. Off by default (the loopback is faster than any CAN
  bus, which lock-step runs use).

Periodic sends (``send_periodic`` of the remote interface) are not supported (nothing here
uses them); such a request is answered with an error.

The server has no authentication, which is why it refuses any non-loopback address. Run it in
a thread of one of the nodes (:meth:`LoopbackBroker.start`) or as its own process::

    python -m pneusus_hil.can.loopback --port 54701 [--queue-frames 256] [--max-frames-per-s N]
"""

from __future__ import annotations

import argparse
import collections
import logging
import signal
import socket
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Any

import can
from can_remote import RemoteServer
from can_remote.protocol import RemoteProtocolBase
from can_remote.server import ClientRequestHandler
from can_remote.websocket import WebSocket, WebsocketClosed, get_accept_key

from pneusus_hil.can.bus_budget import frame_bits
from pneusus_hil.can.loopback_client import BufferedReading
from pneusus_hil.can.transport import DEFAULT_PORTS, is_loopback_host
from pneusus_hil.errors import ConfigError, InterfaceUnavailableError

POLL_INTERVAL_S = 0.05
"""How often the server loop looks for a shutdown request."""

DEFAULT_QUEUE_FRAMES = 256
"""Frames queued per client before the oldest is dropped (0.5 s of the daemon's own traffic;
a client that keeps up never has more than a few)."""

SEND_BUFFER_BYTES = 16384
"""Kernel send buffer of each client connection (a binary frame is 25 bytes on the wire)."""

RECEIVE_BUFFER_BYTES = 32768
"""Kernel receive buffer of each client connection: what a sender held back by
``max_frames_per_s`` can park in the broker's kernel (about 1,300 frames)."""

BURST_FRAMES = 64
"""Frames a sender may send back to back above ``max_frames_per_s`` (token bucket depth)."""

YIELD_FRAMES = 16
"""A receiving thread gives up the GIL after this many frames in a row: with buffered reads it
would otherwise keep it for a whole switch interval (5 ms, hundreds of frames) and overrun the
other clients' queues although their sender threads could keep up."""

_BUS_REQUEST_TIMEOUT_S = 5.0

logger = logging.getLogger(__name__)


def frame_capacity_per_s(bitrate_bit_s: int) -> int:
    """Most 8-byte classic frames a CAN bus at ``bitrate_bit_s`` can carry per second (111 bits
    each without stuffing): 4,504 at 500 kbit/s, 9,009 at 1 Mbit/s."""
    return bitrate_bit_s // frame_bits(8, worst_case=False)


@dataclass(frozen=True)
class ClientCounts:
    """Frame counts of one client connection of the broker."""

    name: str
    sent: int
    """Frames the client sent to the broker."""
    delivered: int
    """Frames written to the client's socket."""
    filtered: int
    """Frames the client's filters kept out (never queued)."""
    dropped: int
    """Frames dropped from the client's full queue (it did not keep up)."""
    throttled_s: float
    """Time the client's sending was held back by ``max_frames_per_s``."""


class _BufferedWebSocket(BufferedReading, WebSocket):
    """python-can-remote's server-side WebSocket with buffered reads."""

    def __init__(self, protocol: str, sock: socket.socket) -> None:
        super().__init__(None, protocol, sock=sock)


class FrameQueue:
    """A bounded FIFO of frames between threads: when full, the oldest frame is dropped."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"a frame queue holds at least 1 frame, got {capacity}")
        self.capacity = capacity
        self.dropped = 0
        self._frames: collections.deque[can.Message] = collections.deque()
        self._ready = threading.Condition()
        self._closed = False

    def __len__(self) -> int:
        return len(self._frames)

    def put(self, message: can.Message) -> None:
        """Append ``message``; drop (and count) the oldest frame if the queue is full."""
        with self._ready:
            if len(self._frames) >= self.capacity:
                self._frames.popleft()
                self.dropped += 1
            self._frames.append(message)
            self._ready.notify()

    def get(self, timeout_s: float) -> can.Message | None:
        """The oldest frame, waiting at most ``timeout_s``; ``None`` on timeout or when closed."""
        with self._ready:
            if not self._frames and not self._closed:
                self._ready.wait(timeout_s)
            if self._closed or not self._frames:
                return None
            return self._frames.popleft()

    def close(self) -> None:
        """Wake the reader; :meth:`get` returns ``None`` from now on."""
        with self._ready:
            self._closed = True
            self._ready.notify_all()


class _Client(RemoteProtocolBase):
    """One client connection: its filters, its bounded queue, its sender thread."""

    def __init__(self, broker: _Broker, websocket: WebSocket, name: str) -> None:
        super().__init__(websocket)
        self._broker = broker
        self.name = name
        event = self.recv(_BUS_REQUEST_TIMEOUT_S)
        if not isinstance(event, dict) or event.get("type") != "bus_request":
            raise ConnectionError("the client did not send a bus request")
        config = event.get("payload", {}).get("config", {})
        self.receive_own_messages = bool(config.get("receive_own_messages", False))
        self._filters = _filters(config.get("can_filters"))
        self._queue = FrameQueue(broker.queue_frames)
        self._counts_lock = threading.Lock()
        self.running = True
        self.sent = self.delivered = self.filtered = 0
        self.throttled_s = 0.0
        self._sender = threading.Thread(target=self._send_to_client, daemon=True,
                                        name=f"loopback-broker-send-{name}")

    def counts(self) -> ClientCounts:
        """Counts so far."""
        return ClientCounts(self.name, self.sent, self.delivered, self.filtered,
                            self._queue.dropped, self.throttled_s)

    def offer(self, message: can.Message) -> None:
        """Queue ``message`` for this client if its filters pass it (from any thread)."""
        if self._filters is not None and not _matches(self._filters, message):
            with self._counts_lock:
                self.filtered += 1
            return
        self._queue.put(message)

    def run(self) -> None:
        """Answer the bus request, then serve the connection until it closes (in the server's
        handler thread). Attach the client to the broker first: a frame published after the
        answer must reach it."""
        self.send("bus_response", {"channel_info": f"pneusus loopback broker ({self.name})"})
        self._sender.start()
        try:
            self._receive_from_client()
        except (OSError, WebsocketClosed, can.CanError) as error:
            logger.info("client %s: %s", self.name, error)
        finally:
            self.running = False
            self._queue.close()
            self._sender.join(timeout=3.0)

    def _receive_from_client(self) -> None:
        rate = self._broker.max_frames_per_s
        tokens, refilled = float(BURST_FRAMES), time.monotonic()
        while self.running:
            event = self.recv()
            if event is None:
                continue
            if not isinstance(event, can.Message):
                if isinstance(event, dict) and event.get("type") in ("periodic_start",
                                                                     "periodic_stop"):
                    self.send_error(NotImplementedError("periodic sends are not supported by "
                                                        "the pneusus loopback broker"))
                continue
            self.sent += 1
            self._broker.publish(self, event)
            if self.sent % YIELD_FRAMES == 0:
                time.sleep(0)  # let the sender threads have the GIL (buffered reads rarely block)
            if rate is None:
                continue
            now = time.monotonic()
            tokens = min(float(BURST_FRAMES), tokens + (now - refilled) * rate)
            refilled = now
            tokens -= 1.0
            if tokens < 0.0:  # hold the sender back: its socket fills, its send blocks
                pause_s = -tokens / rate
                time.sleep(pause_s)
                self.throttled_s += pause_s

    def _send_to_client(self) -> None:
        while self.running:
            message = self._queue.get(0.5)
            if message is None:
                continue
            try:
                self.send_msg(message)
            except OSError as error:
                logger.info("client %s: %s", self.name, error)
                return
            self.delivered += 1


class _Handler(ClientRequestHandler):
    """python-can-remote's request handler, with a :class:`_Client` per WebSocket."""

    server: _Broker

    def start_websocket(self) -> None:
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "").split(",")]
        protocol = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", protocol)
        self.end_headers()
        # Nagle off, as on the client side: a command and the status frames behind it went
        # out as separate small writes, and Nagle held the second until the first was
        # acknowledged (a delayed ACK: up to 40 ms, 20 periods at 500 Hz).
        self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        websocket = _BufferedWebSocket(protocol, self.request)
        try:
            client = _Client(self.server, websocket, self.address_string())
        except (OSError, ConnectionError, WebsocketClosed) as error:
            logger.info("refused a client: %s", error)
            return
        self.server.attach(client)
        try:
            client.run()
        finally:
            self.server.detach(client)


class _Broker(RemoteServer):
    """The server: every client's frames go to every other client's queue."""

    def __init__(self, host: str, port: int, queue_frames: int,
                 max_frames_per_s: float | None) -> None:
        super().__init__(host=host, port=port)
        self.RequestHandlerClass = _Handler
        # Accepted connections inherit the listener's buffer sizes (set before any connection,
        # so the TCP window is negotiated with them).
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self.queue_frames = queue_frames
        self.max_frames_per_s = max_frames_per_s
        self._lock = threading.Lock()
        self._clients: tuple[_Client, ...] = ()
        self._finished: list[ClientCounts] = []

    def attach(self, client: _Client) -> None:
        with self._lock:
            self._clients = (*self._clients, client)
            self.clients.append(client)

    def detach(self, client: _Client) -> None:
        with self._lock:
            self._clients = tuple(c for c in self._clients if c is not client)
            if client in self.clients:
                self.clients.remove(client)
            self._finished.append(client.counts())

    def publish(self, sender: _Client, message: can.Message) -> None:
        message.timestamp = time.time()
        for client in self._clients:  # an immutable snapshot: no lock on the hot path
            if client is not sender or sender.receive_own_messages:
                client.offer(message)

    def counts(self) -> list[ClientCounts]:
        with self._lock:
            return [*self._finished, *(client.counts() for client in self._clients)]


class LoopbackBroker:
    """A running loopback broker; use :meth:`start`, then :meth:`close` (or ``with``)."""

    def __init__(self, server: _Broker, thread: threading.Thread) -> None:
        self._server = server
        self._thread = thread

    @classmethod
    def start(cls, host: str = "127.0.0.1", port: int = DEFAULT_PORTS["loopback"], *,
              queue_frames: int = DEFAULT_QUEUE_FRAMES,
              max_frames_per_s: float | None = None) -> LoopbackBroker:
        """Bind ``host:port`` (``port=0``: any free port) and serve in a daemon thread.

        ``queue_frames``: per-client queue (1..1,000,000 frames); ``max_frames_per_s``: the
        most frames a client may send per second (``None``: no limit).
        """
        if not is_loopback_host(host):
            raise ConfigError("can.channel", host, "a loopback host (127.0.0.1, ::1, localhost)")
        if isinstance(queue_frames, bool) or not 1 <= queue_frames <= 1_000_000:
            raise ConfigError("queue_frames", queue_frames, "allowed: 1 to 1000000 frames")
        if max_frames_per_s is not None and not 1.0 <= max_frames_per_s <= 1e7:
            raise ConfigError("max_frames_per_s", max_frames_per_s,
                              "allowed: 1 to 1e7 frames per second, or None")
        try:
            server = _Broker(host, port, queue_frames, max_frames_per_s)
        except OSError as error:
            raise InterfaceUnavailableError(
                f"loopback CAN broker cannot listen on {host}:{port} ({error.strerror or error}); "
                "fix: connect to the broker already running there, or choose another port"
            ) from None
        bound_port = server.server_address[1]
        thread = threading.Thread(
            target=server.serve_forever,
            kwargs={"poll_interval": POLL_INTERVAL_S},
            name=f"loopback-can-broker-{bound_port}",
            daemon=True,
        )
        thread.start()
        return cls(server, thread)

    @property
    def host(self) -> str:
        """The address the broker listens on."""
        return str(self._server.server_address[0])

    @property
    def port(self) -> int:
        """The TCP port the broker listens on."""
        return int(self._server.server_address[1])

    @property
    def url(self) -> str:
        """The python-can ``remote`` channel of this broker."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}/"

    def client_counts(self) -> list[ClientCounts]:
        """Counts of every client that connected so far (closed ones included)."""
        return self._server.counts()

    def summary(self) -> str:
        """One line: clients and their frames sent, delivered, filtered and dropped."""
        counts = self.client_counts()
        total = {name: sum(getattr(c, name) for c in counts)
                 for name in ("sent", "delivered", "filtered", "dropped")}
        throttled = sum(c.throttled_s for c in counts)
        return (f"{len(counts)} clients, {total['sent']} frames sent, {total['delivered']} "
                f"delivered, {total['filtered']} filtered, {total['dropped']} dropped "
                f"(full queues), senders held back {throttled:.1f} s")

    def wait(self) -> None:
        """Block until the server loop ends (for the foreground command)."""
        self._thread.join()

    def close(self) -> None:
        """Stop serving, disconnect the clients and release the port."""
        self._server.shutdown()
        for client in list(self._server.clients):
            client.terminate(ConnectionAbortedError("loopback CAN broker closed"))
        self._server.server_close()
        self._thread.join(timeout=1.0)

    def __enter__(self) -> LoopbackBroker:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def _filters(value: Any) -> tuple[tuple[int, int, bool | None], ...] | None:
    """``can_filters`` of a bus request as ``(can_id, can_mask, extended)``; None: no filter."""
    if not value:
        return None
    filters = []
    for item in value:
        if not isinstance(item, Mapping):
            raise ConnectionError(f"a CAN filter is a mapping, got {item!r}")
        extended = item.get("extended")
        filters.append((int(item["can_id"]), int(item["can_mask"]),
                        None if extended is None else bool(extended)))
    return tuple(filters)


def _matches(filters: tuple[tuple[int, int, bool | None], ...], message: can.Message) -> bool:
    """python-can's filter rule (``BusABC._matches_filters``)."""
    for can_id, can_mask, extended in filters:
        if extended is not None and extended != message.is_extended_id:
            continue
        if (can_id ^ message.arbitration_id) & can_mask == 0:
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    """Run a broker in the foreground until interrupted (SIGINT or SIGTERM); then print its
    counts."""
    parser = argparse.ArgumentParser(prog="python -m pneusus_hil.can.loopback",
                                     description="Loopback-only CAN broker (python-can-remote).")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORTS["loopback"],
                        help="TCP port (default %(default)s)")
    parser.add_argument("--queue-frames", type=int, default=DEFAULT_QUEUE_FRAMES,
                        help="frames queued per client before the oldest is dropped "
                             "(default %(default)s)")
    parser.add_argument("--max-frames-per-s", type=float, default=None,
                        help="most frames a client may send per second (default: no limit; "
                             f"500 kbit/s carries {frame_capacity_per_s(500_000)})")
    arguments = parser.parse_args(argv)
    try:
        broker = LoopbackBroker.start(arguments.host, arguments.port,
                                      queue_frames=arguments.queue_frames,
                                      max_frames_per_s=arguments.max_frames_per_s)
    except (ConfigError, InterfaceUnavailableError) as error:
        print(f"pneusus-hil loopback broker: error: {error}", file=sys.stderr)
        return 2
    print(f"loopback CAN broker on {broker.url} (interface = \"loopback\", port = {broker.port})",
          flush=True)

    def stop(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        broker.wait()
    except KeyboardInterrupt:
        pass
    finally:
        print(f"loopback CAN broker: {broker.summary()}", flush=True)
        for index, counts in enumerate(broker.client_counts()):
            print(f"  client {index}: {counts.sent} sent, {counts.delivered} delivered, "
                  f"{counts.filtered} filtered, {counts.dropped} dropped, held back "
                  f"{counts.throttled_s:.1f} s", flush=True)
        broker.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
