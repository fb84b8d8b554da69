"""Per-identifier receive filtering (codec, transport, broker) and the broker's bounded queues."""

from __future__ import annotations

import socket
import time
import uuid

import can
import pytest

from pneusus_hil.can.codec import Codec, CodecError, FramePacker
from pneusus_hil.can.frames import (
    SensorAuthenticationFrame,
    SensorFrame,
    StatusFrame,
    SupervisorRequest,
    ValveCommandFrame,
)
from pneusus_hil.can.loopback import (
    DEFAULT_QUEUE_FRAMES,
    FrameQueue,
    LoopbackBroker,
    frame_capacity_per_s,
)
from pneusus_hil.can.loopback_client import RECEIVE_BUFFER_BYTES
from pneusus_hil.can.transport import TransportConfig, open_bus
from pneusus_hil.daemon.config import DAEMON_RECEIVES, daemon_config_from_mapping
from pneusus_hil.errors import ConfigError

RECEIVE_TIMEOUT_S = 2.0
FOREIGN_IDS = (0x101 + 0x500, 0x110, 0x300, 0x7FF, 0x000)


def _message(arbitration_id: int, payload: int = 0) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=payload.to_bytes(8, "little"),
                       is_extended_id=False)


def _drain(bus: can.BusABC, quiet_s: float = 0.3) -> list[can.Message]:
    received = []
    while (message := bus.recv(timeout=quiet_s)) is not None:
        received.append(message)
    return received


def _receive(bus: can.BusABC, count: int, timeout_s: float = 5.0) -> list[can.Message]:
    """Up to ``count`` frames, waiting at most ``timeout_s`` in all (a loaded machine may pause
    a delivering thread for longer than :func:`_drain`'s quiet time), then whatever else comes
    within 0.1 s (so a surplus shows too)."""
    received: list[can.Message] = []
    deadline = time.monotonic() + timeout_s
    while len(received) < count and (left := deadline - time.monotonic()) > 0.0:
        if (message := bus.recv(timeout=left)) is not None:
            received.append(message)
    return received + _drain(bus, 0.1)


def test_can_filters_pass_exactly_the_identifiers_of_the_frames(codec: Codec) -> None:
    filters = codec.can_filters([SupervisorRequest, SensorFrame])
    assert filters == [{"can_id": 0x100, "can_mask": 0x7FF, "extended": False},
                       {"can_id": 0x180, "can_mask": 0x7FF, "extended": False}]
    with pytest.raises(CodecError, match="at least one"):
        codec.can_filters([])
    with pytest.raises(CodecError, match="not frame types of the pneusus DBC: int"):
        codec.can_filters([SensorFrame, int])


def test_the_daemon_config_filters_on_its_frames_unless_switched_off() -> None:
    config = daemon_config_from_mapping({})
    assert config.bus.receive_frames == DAEMON_RECEIVES
    assert [f["can_id"] for f in config.bus.can_filters() or []] == [0x100, 0x180, 0x101]
    off = daemon_config_from_mapping({"bus": {"receive_filter": False}})
    assert off.bus.receive_frames is None and off.bus.can_filters() is None
    with pytest.raises(ConfigError, match=r"bus\.receive_filter"):
        daemon_config_from_mapping({"bus": {"receive_filter": "yes"}})
    with pytest.raises(ConfigError, match="at least one frame type"):
        TransportConfig(receive_frames=())


def test_a_filtered_virtual_bus_receives_only_its_frames(codec: Codec) -> None:
    channel = f"filter-{uuid.uuid4().hex}"
    sender = open_bus(TransportConfig(interface="virtual", channel=channel))
    daemon = open_bus(TransportConfig(interface="virtual", channel=channel,
                                      receive_frames=DAEMON_RECEIVES))
    try:
        for arbitration_id in (*FOREIGN_IDS, 0x100, 0x101, 0x180):
            sender.send(_message(arbitration_id))
        assert [m.arbitration_id for m in _drain(daemon, 0.05)] == [0x100, 0x101, 0x180]
    finally:
        sender.shutdown()
        daemon.shutdown()


def test_the_broker_filters_before_the_client_socket(codec: Codec) -> None:
    """python-can-remote's client does not filter at all, so what arrives was filtered by the
    broker; its counts show the rest was never queued for the client.

    The flood is two frames short of a client's queue bound: the unfiltered client reads only
    after the daemon's drain, and with 300 foreign frames (302 > 256) whether it got every frame
    depended on how many the kernel's socket buffers took off its queue meanwhile (once in CI,
    under load, it read 297 of 302: the oldest dropped as the bounded queue is meant to, or a
    delivery paused beyond the drain's 0.3 s quiet time; it now waits for the count)."""
    flood_frames = DEFAULT_QUEUE_FRAMES - 2
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        config = TransportConfig(interface="loopback", port=broker.port)
        flooder = open_bus(config)
        daemon = open_bus(config, can_filters=codec.can_filters(DAEMON_RECEIVES))
        plain = open_bus(config)
        try:
            packer = FramePacker(codec)
            for index in range(flood_frames):
                flooder.send(_message(FOREIGN_IDS[index % len(FOREIGN_IDS)], index))
            flooder.send(packer.pack(SensorFrame(0.0, 0.0, 0.0)))
            flooder.send(packer.pack(SensorAuthenticationFrame(1, 2)))
            received = _drain(daemon)
            assert [m.arbitration_id for m in received] == [0x100, 0x101]
            assert len(_receive(plain, flood_frames + 2)) == flood_frames + 2
            counts = broker.client_counts()
            assert sorted(c.filtered for c in counts) == [0, 0, flood_frames]
            (filtered,) = (c for c in counts if c.filtered)
            assert filtered.delivered == 2
            assert [c.dropped for c in counts] == [0, 0, 0]  # within every queue's bound
        finally:
            for bus in (flooder, daemon, plain):
                bus.shutdown()


def test_the_config_filter_reaches_the_broker_through_open_bus(codec: Codec) -> None:
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        sender = open_bus(TransportConfig(interface="loopback", port=broker.port))
        emulator = open_bus(TransportConfig(interface="loopback", port=broker.port,
                                            receive_frames=(ValveCommandFrame,)))
        try:
            packer = FramePacker(codec)
            sender.send(packer.pack(SensorFrame(0.0, 0.0, 0.0)))
            sender.send(_message(0x110))
            sender.send(_message(0x300))
            assert [m.arbitration_id for m in _drain(emulator)] == [0x110]
        finally:
            sender.shutdown()
            emulator.shutdown()


def test_the_frame_queue_keeps_the_newest_frames_and_counts_the_dropped() -> None:
    queue = FrameQueue(4)
    for index in range(10):
        queue.put(_message(0x100, index))
    assert len(queue) == 4 and queue.dropped == 6
    taken = [queue.get(0.0) for _ in range(4)]
    assert [int.from_bytes(m.data, "little") for m in taken if m] == [6, 7, 8, 9]
    assert queue.get(0.0) is None
    queue.put(_message(0x100))
    queue.close()
    assert queue.get(1.0) is None  # closed: the reader stops at once
    with pytest.raises(ValueError, match="at least 1"):
        FrameQueue(0)


def test_a_client_that_does_not_read_costs_the_broker_a_bounded_queue() -> None:
    """The backlog of a client that never reads ends in its queue (16 frames here) and the
    kernel buffers; everything beyond is dropped and counted instead of growing memory."""
    frames = 20_000
    with LoopbackBroker.start("127.0.0.1", 0, queue_frames=16) as broker:
        config = TransportConfig(interface="loopback", port=broker.port)
        sender = open_bus(config)
        sleeper = open_bus(config)  # never reads during the flood
        try:
            for index in range(frames):
                sender.send(_message(0x600, index))
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline:
                counts = [c for c in broker.client_counts() if c.sent == 0]
                if sum(c.sent for c in broker.client_counts()) == frames and counts and (
                        counts[0].delivered + counts[0].dropped >= frames - 17):
                    break
                time.sleep(0.05)
            (sleeping,) = (c for c in broker.client_counts() if c.sent == 0)
            assert sleeping.dropped > 0
            assert frames - 17 <= sleeping.delivered + sleeping.dropped <= frames
            received = _drain(sleeper)
            assert len(received) >= sleeping.delivered
            assert int.from_bytes(received[-1].data, "little") == frames - 1  # the newest
        finally:
            sender.shutdown()
            sleeper.shutdown()


def test_a_sender_above_the_frame_rate_is_held_back() -> None:
    assert frame_capacity_per_s(500_000) == 4504 and frame_capacity_per_s(1_000_000) == 9009
    with LoopbackBroker.start("127.0.0.1", 0, max_frames_per_s=2000.0) as broker:
        config = TransportConfig(interface="loopback", port=broker.port)
        sender, receiver = open_bus(config), open_bus(config)
        try:
            for index in range(1064):  # 64 in the burst, then 1000 at 2000 frames/s: 0.5 s
                sender.send(_message(0x600, index))
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and sum(
                    c.sent for c in broker.client_counts()) < 1064:
                time.sleep(0.05)
            (counts,) = (c for c in broker.client_counts() if c.sent)
            assert counts.throttled_s > 0.1
            received = _drain(receiver)
            assert len(received) == 1064  # held back, not dropped
            published_s = received[-1].timestamp - received[64].timestamp  # the broker's times
            assert 0.45 <= published_s <= 2.0
        finally:
            sender.shutdown()
            receiver.shutdown()


def test_broker_options_are_validated() -> None:
    with pytest.raises(ConfigError, match="queue_frames"):
        LoopbackBroker.start("127.0.0.1", 0, queue_frames=0)
    with pytest.raises(ConfigError, match="max_frames_per_s"):
        LoopbackBroker.start("127.0.0.1", 0, max_frames_per_s=0.0)


def test_status_frames_are_not_what_the_daemon_receives() -> None:
    """The daemon's own output never comes back to it through the filter."""
    assert StatusFrame not in DAEMON_RECEIVES and ValveCommandFrame not in DAEMON_RECEIVES


def test_a_loopback_client_has_a_bounded_receive_buffer() -> None:
    with LoopbackBroker.start("127.0.0.1", 0) as broker:
        bus = open_bus(TransportConfig(interface="loopback", port=broker.port))
        try:
            size = bus.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)  # type: ignore
            assert RECEIVE_BUFFER_BYTES <= size <= 2 * RECEIVE_BUFFER_BYTES  # Linux doubles it
        finally:
            bus.shutdown()
