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
"""

from __future__ import annotations

import ipaddress
import re
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can

from pneusus_hil import config as config_helpers
from pneusus_hil.errors import ConfigError, InterfaceUnavailableError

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

    @classmethod
    def from_table(cls, table: Mapping[str, Any], prefix: str = "can.",
                   source: str | None = None) -> TransportConfig:
        """Build from a TOML table (``interface``, ``channel``, ``port``, ``bitrate_bit_s``,
        ``receive_own_messages``); errors name the file, field and value."""
        known = ("interface", "channel", "port", "bitrate_bit_s", "receive_own_messages")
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
        try:
            return cls(**arguments)
        except ConfigError as error:
            field = prefix + error.field.removeprefix("can.")
            raise ConfigError(field, error.value, error.allowed, source) from None


def open_bus(config: TransportConfig) -> can.BusABC:
    """Open the bus ``config`` describes; :class:`InterfaceUnavailableError` if it cannot."""
    opener = {
        "socketcan": _open_socketcan,
        "udp_multicast": _open_udp_multicast,
        "loopback": _open_loopback,
        "virtual": _open_virtual,
    }[config.interface]
    return opener(config)


def socketcan_fix(channel: str, bitrate_bit_s: int) -> str:
    """The shell commands that make a SocketCAN device available."""
    if channel.startswith("vcan"):
        return (f"sudo modprobe vcan && sudo ip link add dev {channel} type vcan "
                f"&& sudo ip link set up {channel}")
    return (f"sudo ip link set {channel} type can bitrate {bitrate_bit_s} "
            f"&& sudo ip link set up {channel}")


def _open_socketcan(config: TransportConfig) -> can.BusABC:
    channel = config.resolved_channel
    try:
        return can.Bus(interface="socketcan", channel=channel, fd=False,
                       receive_own_messages=config.receive_own_messages)
    except (OSError, can.CanError) as error:
        raise InterfaceUnavailableError(
            f"socketcan interface {channel} cannot be opened ({_reason(error)}); "
            f"fix: {socketcan_fix(channel, config.bitrate_bit_s)} "
            f"(or use interface = \"loopback\" without root)"
        ) from None


def _open_udp_multicast(config: TransportConfig) -> can.BusABC:
    group, port = config.resolved_channel, config.resolved_port
    try:
        # receive_own_messages is not passed: python-can refuses True, and the socket's
        # multicast loopback delivers own frames anyway.
        return can.Bus(interface="udp_multicast", channel=group, port=port, hop_limit=1, fd=False)
    except (OSError, can.CanError, RuntimeError) as error:
        raise InterfaceUnavailableError(
            f"udp_multicast group {group} port {port} cannot be opened ({_reason(error)}); "
            "fix: a multicast route, e.g. in a private namespace: unshare -n sh -c 'ip link set "
            "lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec ...'"
        ) from None


def _open_loopback(config: TransportConfig) -> can.BusABC:
    host, port = config.resolved_channel, config.resolved_port
    url = f"ws://{_url_host(host)}:{port}/"
    try:
        return can.Bus(interface="remote", channel=url,
                       receive_own_messages=config.receive_own_messages)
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


def _open_virtual(config: TransportConfig) -> can.BusABC:
    return can.Bus(interface="virtual", channel=config.resolved_channel,
                   receive_own_messages=config.receive_own_messages)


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
