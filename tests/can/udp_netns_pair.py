"""Two processes over python-can udp_multicast; run ONLY inside a private network namespace.

``python udp_netns_pair.py parent PORT COUNT`` starts ``... child PORT COUNT`` (same namespace,
inherited), waits until the child's bus is open, then sends COUNT corner sensor frames; the child
answers each accepted frame with a valve command carrying the sensor counter and a voltage of
100 V/m times the body height. The parent prints one JSON line with its findings. Every loop is
bounded in time and in count. Both refuse to run when any interface other than ``lo`` exists,
so no multicast ever leaves the namespace.
"""

from __future__ import annotations

import json
import socket
import statistics
import subprocess
import sys
import time

from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import (
    ControllerSelection,
    DaemonState,
    SensorFrame,
    ValveCommandFrame,
)
from pneusus_hil.can.monitor import ReceiveMonitor
from pneusus_hil.can.transport import TransportConfig, open_bus

DEADLINE_S = 20.0
REPLY_TIMEOUT_S = 1.0


def require_private_namespace() -> None:
    names = sorted(name for _, name in socket.if_nameindex())
    if names != ["lo"]:
        print(f"refusing to send multicast outside a private network namespace: {names}",
              file=sys.stderr)
        sys.exit(3)


def child(port: int, count: int) -> int:
    codec = Codec.from_dbc()
    bus = open_bus(TransportConfig(interface="udp_multicast", port=port))
    monitor = ReceiveMonitor(codec, [SensorFrame])
    packer = FramePacker(codec)
    answered = 0
    try:
        print("ready", flush=True)
        start = time.monotonic()
        while answered < count and time.monotonic() - start < DEADLINE_S:
            message = bus.recv(0.1)
            if message is None:
                continue
            frame = monitor.on_message(time.monotonic(), message)
            if isinstance(frame, SensorFrame):
                bus.send(packer.pack(ValveCommandFrame(
                    valve_voltage_v=round(100.0 * frame.body_height_m, 3),
                    controller=ControllerSelection.PROPOSED,
                    daemon_state=DaemonState.ACTIVE,
                    sensor_counter=frame.counter,
                )))
                answered += 1
    finally:
        bus.shutdown()
    return 0 if answered == count else 4


def parent(port: int, count: int) -> int:
    process = subprocess.Popen([sys.executable, __file__, "child", str(port), str(count)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout is not None
    if process.stdout.readline().strip() != "ready":  # the child prints it once its bus is open
        process.kill()
        print(json.dumps({"error": "child not ready", "stderr": process.communicate()[1]}))
        return 5
    codec = Codec.from_dbc()
    bus = open_bus(TransportConfig(interface="udp_multicast", port=port))
    monitor = ReceiveMonitor(codec, [ValveCommandFrame])
    packer = FramePacker(codec)
    replies, round_trips_s = [], []
    try:
        start = time.monotonic()
        for index in range(count):
            if time.monotonic() - start > DEADLINE_S:
                break
            sent = packer.pack(SensorFrame(index * 1e-3, 0.0, 1000.0 * index))
            sent_at = time.monotonic()
            bus.send(sent)
            while time.monotonic() - sent_at < REPLY_TIMEOUT_S:
                message = bus.recv(0.05)
                if message is None:
                    continue
                frame = monitor.on_message(time.monotonic(), message)
                if isinstance(frame, ValveCommandFrame):
                    round_trips_s.append(time.monotonic() - sent_at)
                    replies.append([frame.sensor_counter, frame.valve_voltage_v,
                                    codec.decode_message(sent).counter])
                    break
    finally:
        bus.shutdown()
    try:
        _, child_errors = process.communicate(timeout=DEADLINE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        _, child_errors = process.communicate()
    counts = monitor.counts()
    print(json.dumps({
        "replies": replies,
        "child_returncode": process.returncode,
        "child_stderr": child_errors[-2000:],
        "accepted": counts.accepted,
        "failures": counts.failures,
        "ignored_own_frames": counts.ignored,
        "median_round_trip_ms": 1e3 * statistics.median(round_trips_s) if round_trips_s else None,
    }))
    return 0


if __name__ == "__main__":
    require_private_namespace()
    role, port_text, count_text = sys.argv[1:4]
    runner = parent if role == "parent" else child
    sys.exit(runner(int(port_text), int(count_text)))
