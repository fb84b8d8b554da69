"""Transports: the factory, its error messages, the virtual bus and the loopback broker."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import uuid

import pytest

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import ControllerSelection, DaemonState, SensorFrame, ValveCommandFrame
from pneusus_hil.can.loopback import LoopbackBroker
from pneusus_hil.can.transport import (
    ConnectInterruptedError,
    TransportConfig,
    open_bus,
    open_bus_within,
)
from pneusus_hil.errors import ConfigError, InterfaceUnavailableError

RECEIVE_TIMEOUT_S = 2.0


def free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_unavailable_socketcan_names_the_interface_and_the_vcan_fix() -> None:
    # This kernel has no SocketCAN; on one that has, vcan97 does not exist: the same error path.
    with pytest.raises(InterfaceUnavailableError) as error:
        open_bus(TransportConfig(interface="socketcan", channel="vcan97"))
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith("socketcan interface vcan97 cannot be opened")
    assert "sudo modprobe vcan && sudo ip link add dev vcan97 type vcan" in message
    assert "sudo ip link set up vcan97" in message


def test_unavailable_can0_suggests_setting_the_bitrate() -> None:
    config = TransportConfig(interface="socketcan", channel="can97", bitrate_bit_s=1_000_000)
    with pytest.raises(InterfaceUnavailableError, match="set can97 type can bitrate 1000000"):
        open_bus(config)


def test_cli_prints_the_unavailable_interface_as_one_line() -> None:
    code = textwrap.dedent("""
        import sys
        from pneusus_hil.can.transport import TransportConfig, open_bus
        from pneusus_hil.errors import PneususError
        try:
            open_bus(TransportConfig(interface="socketcan", channel="vcan97"))
        except PneususError as error:
            print(f"pneusus-hil: error: {error}", file=sys.stderr)
            sys.exit(2)
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "vcan97" in lines[0] and "ip link add dev vcan97" in lines[0]


@pytest.mark.parametrize(("arguments", "field"), [
    ({"interface": "pcan"}, "can.interface"),
    ({"interface": "udp_multicast", "channel": "192.168.1.5"}, "can.channel"),
    ({"interface": "loopback", "channel": "192.168.1.5"}, "can.channel"),
    ({"interface": "socketcan", "channel": "can 0"}, "can.channel"),
    ({"bitrate_bit_s": 400_000}, "can.bitrate_bit_s"),
    ({"port": 0}, "can.port"),
])
def test_config_is_validated(arguments: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        TransportConfig(**arguments)  # type: ignore[arg-type]


def test_config_from_table_names_the_file_and_field() -> None:
    config = TransportConfig.from_table({"interface": "udp_multicast", "port": 43200})
    assert (config.resolved_channel, config.resolved_port) == ("239.74.163.2", 43200)
    assert TransportConfig().description == "loopback 127.0.0.1:54701"
    with pytest.raises(ConfigError, match=r"daemon\.toml: can\.chanel = 'x': unknown field"):
        TransportConfig.from_table({"chanel": "x"}, source="daemon.toml")
    with pytest.raises(ConfigError, match=r"daemon\.toml: can\.channel = '10\.0\.0\.1'"):
        TransportConfig.from_table({"channel": "10.0.0.1"}, source="daemon.toml")


def test_virtual_bus_carries_codec_frames_in_one_process(codec: Codec) -> None:
    config = TransportConfig(interface="virtual", channel=f"test-{uuid.uuid4().hex}")
    sender, receiver = open_bus(config), open_bus(config)
    try:
        frame = SensorFrame(0.01, -0.02, 4992.0)  # on the 24 Pa grid
        sender.send(FramePacker(codec).pack(frame))
        message = receiver.recv(RECEIVE_TIMEOUT_S)
        assert message is not None
        assert codec.decode_message(message) == SensorFrame(0.01, -0.02, 4992.0, counter=1)
    finally:
        sender.shutdown()
        receiver.shutdown()


def test_loopback_broker_relays_between_clients_but_not_back_to_the_sender(codec: Codec) -> None:
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        config = TransportConfig(interface="loopback", port=broker.port)
        first, second = open_bus(config), open_bus(config)
        try:
            packer = FramePacker(codec)
            command = ValveCommandFrame(1.5, ControllerSelection.PPF, DaemonState.ACTIVE)
            first.send(packer.pack(command))
            message = second.recv(RECEIVE_TIMEOUT_S)
            assert message is not None
            assert codec.decode_message(message).valve_voltage_v == 1.5  # type: ignore[union-attr]
            assert first.recv(0.05) is None
        finally:
            first.shutdown()
            second.shutdown()


def test_loopback_works_across_processes_without_root(codec: Codec) -> None:
    child = textwrap.dedent("""
        import sys
        from pneusus_hil.can.codec import Codec, FramePacker
        from pneusus_hil.can.frames import SensorFrame
        from pneusus_hil.can.transport import TransportConfig, open_bus
        codec = Codec.from_dbc()
        bus = open_bus(TransportConfig(interface="loopback", port=int(sys.argv[1])))
        try:
            packer = FramePacker(codec)
            for _ in range(50):  # bounded: wait at most 50 x 0.1 s for the parent's command
                bus.send(packer.pack(SensorFrame(0.001, 0.0, 96.0)))
                message = bus.recv(0.1)
                if message is not None and message.arbitration_id == 0x110:
                    print("command", codec.decode_message(message).valve_voltage_v)
                    break
        finally:
            bus.shutdown()
    """)
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        bus = open_bus(TransportConfig(interface="loopback", port=broker.port))
        try:
            process = subprocess.Popen([sys.executable, "-c", child, str(broker.port)],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            message = bus.recv(30.0)
            assert message is not None, process.communicate(timeout=10)
            assert codec.decode_message(message).bellow_pressure_pa == 96.0  # type: ignore[union-attr]
            bus.send(FramePacker(codec).pack(
                ValveCommandFrame(-2.0, ControllerSelection.PROPOSED, DaemonState.ACTIVE)))
            stdout, stderr = process.communicate(timeout=30)
            assert process.returncode == 0, stderr
            assert "command -2.0" in stdout
        finally:
            bus.shutdown()


def test_loopback_without_broker_names_the_url_and_the_fix() -> None:
    port = free_tcp_port()
    with pytest.raises(InterfaceUnavailableError) as error:
        open_bus(TransportConfig(interface="loopback", port=port))
    message = str(error.value)
    assert "\n" not in message
    assert f"loopback CAN broker at ws://127.0.0.1:{port}/ is not reachable" in message
    assert f"python -m pneusus_hil.can.loopback --port {port}" in message


def test_loopback_broker_refuses_non_loopback_addresses_and_busy_ports() -> None:
    with pytest.raises(ConfigError, match="loopback host"):
        LoopbackBroker.start("0.0.0.0", 0)
    with (
        LoopbackBroker.start("127.0.0.1", 0) as broker,
        pytest.raises(InterfaceUnavailableError, match=f"127.0.0.1:{broker.port}"),
    ):
        LoopbackBroker.start("127.0.0.1", broker.port)




class _SilentListener:
    """A TCP port that accepts connections and never answers: not a broker."""

    def __init__(self) -> None:
        self.socket = socket.socket()
        self.socket.bind(("127.0.0.1", 0))
        self.socket.listen(8)
        self.port = self.socket.getsockname()[1]

    def close(self) -> None:
        self.socket.close()


def test_a_port_that_never_answers_gives_up_in_time_with_one_line() -> None:
    silent = _SilentListener()
    try:
        with pytest.raises(InterfaceUnavailableError) as error:
            open_bus_within(TransportConfig(interface="loopback", port=silent.port), 0.3)
    finally:
        silent.close()
    message = str(error.value)
    assert "did not answer within 0.3 s" in message and "\n" not in message


def test_a_stop_request_ends_the_wait_for_a_connection() -> None:
    silent = _SilentListener()
    try:
        with pytest.raises(ConnectInterruptedError):
            open_bus_within(TransportConfig(interface="loopback", port=silent.port), 30.0,
                            stop_requested=lambda: True)
    finally:
        silent.close()
