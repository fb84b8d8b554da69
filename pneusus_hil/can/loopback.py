"""The loopback CAN broker: the embedded default bus for several processes without root.

A python-can-remote ``RemoteServer`` listening on a loopback address only. Every client
(``TransportConfig(interface="loopback")``, python-can interface ``remote``) gets its own
python-can ``virtual`` bus inside the broker process, all on one channel, so a frame sent by one
client reaches every other client (not the sender unless it asked for ``receive_own_messages``).
Measured here: about 0.1 ms median one-way latency, 0.2 ms p99.

The server has no authentication, which is why it refuses any non-loopback address. Run it in
a thread of one of the nodes (:meth:`LoopbackBroker.start`) or as its own process::

    python -m pneusus_hil.can.loopback --port 54701
"""

from __future__ import annotations

import argparse
import sys
import threading
from types import TracebackType

from can_remote import RemoteServer

from pneusus_hil.can.transport import DEFAULT_PORTS, is_loopback_host
from pneusus_hil.errors import ConfigError, InterfaceUnavailableError

POLL_INTERVAL_S = 0.05
"""How often the server loop looks for a shutdown request."""


class LoopbackBroker:
    """A running loopback broker; use :meth:`start`, then :meth:`close` (or ``with``)."""

    def __init__(self, server: RemoteServer, thread: threading.Thread) -> None:
        self._server = server
        self._thread = thread

    @classmethod
    def start(cls, host: str = "127.0.0.1",
              port: int = DEFAULT_PORTS["loopback"]) -> LoopbackBroker:
        """Bind ``host:port`` (``port=0``: any free port) and serve in a daemon thread."""
        if not is_loopback_host(host):
            raise ConfigError("can.channel", host, "a loopback host (127.0.0.1, ::1, localhost)")
        try:
            server = RemoteServer(host=host, port=port, interface="virtual", channel="pneusus")
        except OSError as error:
            raise InterfaceUnavailableError(
                f"loopback CAN broker cannot listen on {host}:{port} ({error.strerror or error}); "
                "fix: connect to the broker already running there, or choose another port"
            ) from None
        bound_port = server.server_address[1]
        # One virtual channel per broker, so two brokers in one process stay apart.
        server.config["channel"] = f"pneusus-loopback-{bound_port}"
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


def main(argv: list[str] | None = None) -> int:
    """Run a broker in the foreground until interrupted."""
    parser = argparse.ArgumentParser(prog="python -m pneusus_hil.can.loopback",
                                     description="Loopback-only CAN broker (python-can-remote).")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORTS["loopback"],
                        help="TCP port (default %(default)s)")
    arguments = parser.parse_args(argv)
    try:
        broker = LoopbackBroker.start(arguments.host, arguments.port)
    except (ConfigError, InterfaceUnavailableError) as error:
        print(f"pneusus-hil loopback broker: error: {error}", file=sys.stderr)
        return 2
    print(f"loopback CAN broker on {broker.url} (interface = \"loopback\", port = {broker.port})",
          flush=True)
    try:
        broker.wait()
    except KeyboardInterrupt:
        pass
    finally:
        broker.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
