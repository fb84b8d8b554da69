"""Bus transports: one factory, :func:`open_bus`, from a small frozen :class:`TransportConfig`.

Interfaces:

* ``socketcan``: a kernel CAN device (``can0`` on the ECU host, ``vcan0`` on a dev host);
* ``udp_multicast``: python-can's UDP multicast bus for several processes (hop limit 1). It has
  no ordering guarantee, and every process also receives its own frames (multicast loopback),
  whatever ``receive_own_messages`` says; the receive monitor ignores frames it does not watch;
* ``loopback``: the embedded default, no root needed: a python-can-remote client of a
  :class:`~pneusus_hil.can.loopback.LoopbackBroker` listening on 127.0.0.1 only;
* ``virtual``: python-can's in-process virtual bus (one process, tests).

An interface that cannot be opened raises :class:`~pneusus_hil.errors.InterfaceUnavailableError`
whose one-line message names the interface and the fix.

Receive filtering: a node receives only the frames it consumes when its config names them
(:attr:`TransportConfig.receive_frames`, resolved in the DBC :attr:`TransportConfig.dbc_path`)
or :func:`open_bus` is given ``can_filters`` (:meth:`pneusus_hil.can.codec.Codec.can_filters`).
Where the filter acts, per interface (python-can 4.6, python-can-remote 0.3):

* ``socketcan``: in the kernel (``CAN_RAW_FILTER``): other frames never reach the process;
* ``loopback``: in the broker. python-can-remote's client ignores filters itself (its ``recv``
  bypasses python-can's software filter, and ``set_filters`` after opening does nothing); it
  sends the ``can_filters`` it was opened with to the server, and the
  :class:`~pneusus_hil.can.loopback.LoopbackBroker` drops every other frame before it queues
  it for this client, so a flood on other identifiers never reaches its socket. The client's
  receive buffer is bounded (:mod:`pneusus_hil.can.loopback_client`), so a backlog on the
  identifiers it does consume stays in the broker's bounded queue, not in the kernel;
* ``udp_multicast`` and ``virtual``: python-can's software filter in ``recv`` (the process
  still reads every datagram or queued frame, but the loop never sees them).

The daemon's ``[bus]`` table turns the filter on by default (``receive_filter = true``) with the
frames it consumes (:data:`pneusus_hil.daemon.config.DAEMON_RECEIVES`), so ``pneusus-hil run``
filters without any change to its loop.
"""

from __future__ import annotations

import ipaddress
import re
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from pneusus_hil import config as config_helpers
from pneusus_hil.can.codec import DEFAULT_DBC_PATH, Codec
from pneusus_hil.can.loopback_client import LoopbackBus
from pneusus_hil.errors import ConfigError, InterfaceUnavailableError

CanFilters = Sequence[Mapping[str, int | bool]]
"""python-can ``can_filters``: dicts of ``can_id``, ``can_mask`` and optionally ``extended``."""

INTERFACES: tuple[str, ...] = ("socketcan", "udp_multicast", "loopback", "virtual")
BITRATES_BIT_S: tuple[int, ...] = (125_000, 250_000, 500_000, 1_000_000)

DEFAULT_CHANNELS: dict[str, str] = {
    "socketcan": "vcan0",
    "udp_multicast": "239.74.163.2",
    "loopback": "127.0.0.1",
    "virtual": "pneusus",
}
DEFAULT_PORTS: dict[str, int] = {"udp_multicast": 43113, "loopback": 54701}

_SOCKETCAN_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,14}$")
_LOOPBACK_HOSTS = ("localhost",)


@dataclass(frozen=True)
class TransportConfig:
    """Which bus to open. ``channel``/``port`` ``None`` take the interface's default."""

    interface: str = "loopback"
    channel: str | None = None
    """socketcan: device name; udp_multicast: multicast group; loopback: host (loopback only);
    virtual: channel name."""
    port: int | None = None
    """udp_multicast: UDP port (43113); loopback: broker TCP port (54701)."""
    bitrate_bit_s: int = 500_000
    """Nominal bitrate; set on a real device with ``ip link``, used for the bus budget."""
    receive_own_messages: bool = False
    receive_frames: tuple[type, ...] | None = None
    """Frame types this node consumes; :func:`open_bus` filters on their identifiers (see
    the module docstring). ``None``: every frame."""
    dbc_path: Path | None = None
    """The CAN matrix that gives ``receive_frames`` their identifiers (``None``: the shipped
    one)."""

    def __post_init__(self) -> None:
        config_helpers.choice(self.interface, "can.interface", INTERFACES)
        if self.bitrate_bit_s not in BITRATES_BIT_S:
            allowed = ", ".join(str(rate) for rate in BITRATES_BIT_S)
            raise ConfigError("can.bitrate_bit_s", self.bitrate_bit_s, f"allowed: {allowed}")
        if self.port is not None:
            config_helpers.integer(self.port, "can.port", low=1, high=65535)
        channel = self.resolved_channel
        if self.interface == "socketcan" and not _SOCKETCAN_NAME.match(channel):
            raise ConfigError("can.channel", channel, "a network device name such as can0 or vcan0")
        if self.interface == "udp_multicast" and not _is_multicast(channel):
            raise ConfigError("can.channel", channel, "a multicast group (224.0.0.0/4, ff00::/8)")
        if self.interface == "loopback" and not is_loopback_host(channel):
            raise ConfigError("can.channel", channel, "a loopback host (127.0.0.1, ::1, localhost)")
        if self.interface == "virtual" and not channel:
            raise ConfigError("can.channel", channel, "a non-empty channel name")
        if self.receive_frames is not None and not self.receive_frames:
            raise ConfigError("can.receive_frames", self.receive_frames,
                              "at least one frame type, or None for every frame")

    @property
    def resolved_channel(self) -> str:
        """The channel, or the interface's default."""
        return self.channel if self.channel is not None else DEFAULT_CHANNELS[self.interface]

    @property
    def resolved_port(self) -> int | None:
        """The port, or the interface's default (``None`` where no port applies)."""
        return self.port if self.port is not None else DEFAULT_PORTS.get(self.interface)

    @property
    def description(self) -> str:
        """Short human name, e.g. ``udp_multicast 239.74.163.2:43113``."""
        port = self.resolved_port
        return f"{self.interface} {self.resolved_channel}" + (f":{port}" if port else "")

    def can_filters(self) -> list[dict[str, int | bool]] | None:
        """The python-can filters of :attr:`receive_frames` (``None``: no filter)."""
        if self.receive_frames is None:
            return None
        return Codec.from_dbc(self.dbc_path or DEFAULT_DBC_PATH).can_filters(self.receive_frames)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], prefix: str = "can.",
                   source: str | None = None, receive_frames: tuple[type, ...] | None = None,
                   dbc_path: Path | None = None) -> TransportConfig:
        """Build from a TOML table (``interface``, ``channel``, ``port``, ``bitrate_bit_s``,
        ``receive_own_messages``, ``receive_filter``); errors name the file, field and value.

        ``receive_frames``: the frames the node consumes, filtered on unless the table says
        ``receive_filter = false``; ``dbc_path`` gives their identifiers.
        """
        known = ("interface", "channel", "port", "bitrate_bit_s", "receive_own_messages",
                 "receive_filter")
        config_helpers.reject_unknown_keys(table, known, prefix, source)
        arguments: dict[str, Any] = {}
        if "interface" in table:
            arguments["interface"] = config_helpers.choice(
                table["interface"], f"{prefix}interface", INTERFACES, source)
        if "channel" in table:
            arguments["channel"] = config_helpers.text(table["channel"], f"{prefix}channel", source)
        if "port" in table:
            arguments["port"] = config_helpers.integer(
                table["port"], f"{prefix}port", low=1, high=65535, source=source)
        if "bitrate_bit_s" in table:
            bitrate = table["bitrate_bit_s"]
            if isinstance(bitrate, bool) or bitrate not in BITRATES_BIT_S:
                allowed = ", ".join(str(rate) for rate in BITRATES_BIT_S)
                raise ConfigError(f"{prefix}bitrate_bit_s", bitrate, f"allowed: {allowed}",
                                  source)
            arguments["bitrate_bit_s"] = int(bitrate)
        if "receive_own_messages" in table:
            arguments["receive_own_messages"] = config_helpers.boolean(
                table["receive_own_messages"], f"{prefix}receive_own_messages", source)
        receive_filter = config_helpers.boolean(
            table.get("receive_filter", True), f"{prefix}receive_filter", source)
        if receive_filter and receive_frames is not None:
            arguments["receive_frames"] = tuple(receive_frames)
            arguments["dbc_path"] = dbc_path
        try:
            return cls(**arguments)
        except ConfigError as error:
            field = prefix + error.field.removeprefix("can.")
            raise ConfigError(field, error.value, error.allowed, source) from None


def open_bus(config: TransportConfig, can_filters: CanFilters | None = None) -> can.BusABC:
    """Open the bus ``config`` describes; :class:`InterfaceUnavailableError` if it cannot.

    ``can_filters`` (python-can filters, e.g. from
    :meth:`~pneusus_hil.can.codec.Codec.can_filters`) take the place of the config's
    :attr:`~TransportConfig.receive_frames`; where they act is in the module docstring.
    """
    opener = {
        "socketcan": _open_socketcan,
        "udp_multicast": _open_udp_multicast,
        "loopback": _open_loopback,
        "virtual": _open_virtual,
    }[config.interface]
    filters = can_filters if can_filters is not None else config.can_filters()
    return opener(config, [dict(item) for item in filters] if filters else None)


def socketcan_fix(channel: str, bitrate_bit_s: int) -> str:
    """The shell commands that make a SocketCAN device available."""
    if channel.startswith("vcan"):
        return (f"sudo modprobe vcan && sudo ip link add dev {channel} type vcan "
                f"&& sudo ip link set up {channel}")
    return (f"sudo ip link set {channel} type can bitrate {bitrate_bit_s} "
            f"&& sudo ip link set up {channel}")


def _open_socketcan(config: TransportConfig, filters: list[dict] | None) -> can.BusABC:
    channel = config.resolved_channel
    try:
        return can.Bus(interface="socketcan", channel=channel, fd=False,
                       receive_own_messages=config.receive_own_messages, can_filters=filters)
    except (OSError, can.CanError) as error:
        raise InterfaceUnavailableError(
            f"socketcan interface {channel} cannot be opened ({_reason(error)}); "
            f"fix: {socketcan_fix(channel, config.bitrate_bit_s)} "
            f"(or use interface = \"loopback\" without root)"
        ) from None


def _open_udp_multicast(config: TransportConfig, filters: list[dict] | None) -> can.BusABC:
    group, port = config.resolved_channel, config.resolved_port
    try:
        # receive_own_messages is not passed: python-can refuses True, and the socket's
        # multicast loopback delivers own frames anyway.
        return can.Bus(interface="udp_multicast", channel=group, port=port, hop_limit=1, fd=False,
                       can_filters=filters)
    except (OSError, can.CanError, RuntimeError) as error:
        raise InterfaceUnavailableError(
            f"udp_multicast group {group} port {port} cannot be opened ({_reason(error)}); "
            "fix: a multicast route, e.g. in a private namespace: unshare -n sh -c 'ip link set "
            "lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec ...'"
        ) from None


def _open_loopback(config: TransportConfig, filters: list[dict] | None) -> can.BusABC:
    host, port = config.resolved_channel, config.resolved_port
    url = f"ws://{_url_host(host)}:{port}/"
    try:
        # The filters travel to the broker in the bus request and act there (module docstring);
        # LoopbackBus is python-can-remote's RemoteBus with a bounded receive buffer.
        bus = LoopbackBus(url, receive_own_messages=config.receive_own_messages,
                          can_filters=filters)
    except (OSError, can.CanError) as error:
        raise InterfaceUnavailableError(
            f"loopback CAN broker at {url} is not reachable ({_reason(error)}); "
            f"fix: start it with: python -m pneusus_hil.can.loopback --port {port}"
        ) from None
    except Exception as error:  # python-can-remote asserts on a handshake it does not expect
        raise InterfaceUnavailableError(
            f"what listens at {url} is not a loopback CAN broker ({type(error).__name__}"
            f"{': ' + _reason(error) if str(error) else ''}); fix: start the broker with: "
            f"python -m pneusus_hil.can.loopback --port {port}, or choose another port"
        ) from None
    return bus


def _open_virtual(config: TransportConfig, filters: list[dict] | None) -> can.BusABC:
    return can.Bus(interface="virtual", channel=config.resolved_channel,
                   receive_own_messages=config.receive_own_messages, can_filters=filters)


def _reason(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


def _is_multicast(address: str) -> bool:
    try:
        return ipaddress.ip_address(address).is_multicast
    except ValueError:
        return False


def is_loopback_host(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host in _LOOPBACK_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


class ConnectInterruptedError(Exception):
    """:func:`open_bus_within` gave up because the caller asked it to stop (a signal)."""


def open_bus_within(config: TransportConfig, timeout_s: float,
                    stop_requested: Callable[[], bool] = lambda: False,
                    poll_s: float = 0.05) -> can.BusABC:
    """:func:`open_bus`, giving up after ``timeout_s`` s or as soon as ``stop_requested()``.

    The connection is made in a helper thread while this thread looks at the clock and at
    ``stop_requested`` every ``poll_s`` s, so a peer that accepts the TCP connection and then
    never answers (a port held by something that is not a broker) cannot hang the caller, and a
    signal is honoured while connecting. Raises :class:`InterfaceUnavailableError` on a timeout
    or a failure (one line naming the bus), :class:`ConnectInterruptedError` when asked to stop.
    A connection that completes after the caller gave up is closed.
    """
    result: dict[str, Any] = {}
    abandoned = threading.Event()

    def connect() -> None:
        try:
            bus = open_bus(config)
        except BaseException as error:  # reported to the caller
            result["error"] = error
            return
        result["bus"] = bus
        if abandoned.is_set():
            bus.shutdown()

    thread = threading.Thread(target=connect, name="pneusus-bus-connect", daemon=True)
    thread.start()
    deadline_s = time.monotonic() + timeout_s
    while thread.is_alive():
        thread.join(poll_s)
        if not thread.is_alive():
            break
        if stop_requested():
            abandoned.set()
            raise ConnectInterruptedError(f"stopped while connecting to {config.description}")
        if time.monotonic() >= deadline_s:
            abandoned.set()
            raise InterfaceUnavailableError(
                f"{config.description} did not answer within {timeout_s:g} s of connecting; "
                "fix: check that the bus (or the loopback broker on that port) is up"
            )
    if "error" in result:
        error = result["error"]
        if isinstance(error, InterfaceUnavailableError):
            raise error
        raise InterfaceUnavailableError(
            f"{config.description} cannot be opened ({type(error).__name__}: {_reason(error)})"
        ) from None
    return result["bus"]
