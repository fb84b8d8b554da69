"""Fault injection of the plant emulator: a schedule from the scenario TOML, pure and seeded.

A scenario lists faults as an array of tables; each one is active for ``start_s <= t < end_s``
in plant time (``end_s`` absent: to the end of the run) and several may be active at once::

    [[faults]]
    kind = "drop"              # lose sensor frames
    start_s = 3.0
    end_s = 3.5
    probability = 0.2          # each frame starts a burst with this probability
    burst_frames = 1           # frames lost per burst

    [[faults]]
    kind = "offset"
    channel = "body_height_m"  # body_height_m | wheel_height_m | bellow_pressure_pa
    offset = 0.002             # in the channel's unit (m or Pa)
    start_s = 4.0

Kinds and their keys (besides ``kind``, ``start_s``, ``end_s`` and ``seed``):

===================== =============================== =====================================
kind                  keys (default)                   effect
===================== =============================== =====================================
drop                  probability (1), burst_frames (1) sensor frames are not delivered
delay                 delay_s (0), jitter_s (0)         delivered delay_s + U(0, jitter_s) late
stuck_sensor          channel, value (the value at      the channel holds one value
                      the fault start)
offset                channel, offset                   value + offset
gain                  channel, gain                     value * gain
noise                 channel, std                      value + N(0, std^2)
quantisation          channel, step                     value rounded to a multiple of step
crc_corruption        probability (1)                   one bit of the CRC byte flipped
counter_freeze        -                                 E2E counter held (CRC recomputed)
counter_skip          skip (1), probability (1)         counter advanced by skip extra steps
wrong_length          length_bytes (7), 0..7            frame cut (or zero-padded) to length
wrong_data_id         data_id (the ValveCommand's)      CRC computed with another Data ID
babbling              rate_hz (2000), arbitration_id    random frames (random identifier if
                      (random)                          none is given, random length/bytes)
valve_stuck           voltage_v (the voltage applied    the valve executes one voltage
                      at the fault start)
valve_reduced_flow    flow_factor                       flow = flow_factor * commanded flow
supply_pressure_loss  supply_fraction (0)               filling flow scaled by the fraction
                                                        (the exhaust still works)
===================== =============================== =====================================

The sensor faults act on the values before the wire quantisation (:meth:`sensor_values`), the
bus faults on the encoded sensor frame (:meth:`transmit`), the babbling node adds frames
(:meth:`babble`) and the valve faults act on the voltage the plant integrates
(:meth:`valve_voltage_v`); the recorded ``valve_voltage_v`` stays the commanded one. Every fault
has its own ``random.Random(seed)`` (default seed: 1 + its index), so a run is reproducible.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import random
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pneusus_hil.can import e2e
from pneusus_hil.config import choice, integer, number, reject_unknown_keys, table
from pneusus_hil.errors import ConfigError

CHANNELS: tuple[str, ...] = ("body_height_m", "wheel_height_m", "bellow_pressure_pa")
"""Sensor channels, named as the fields of :class:`pneusus_hil.can.frames.SensorFrame`."""

SENSOR_KINDS = ("stuck_sensor", "offset", "gain", "noise", "quantisation")
BUS_KINDS = ("drop", "delay", "crc_corruption", "counter_freeze", "counter_skip",
             "wrong_length", "wrong_data_id", "babbling")
VALVE_KINDS = ("valve_stuck", "valve_reduced_flow", "supply_pressure_loss")
FAULT_KINDS: tuple[str, ...] = SENSOR_KINDS + BUS_KINDS + VALVE_KINDS

_NONE = (None, None)
#: kind -> {key: (default or None if required, (low, high))}; "channel" is handled apart.
_KEYS: dict[str, dict[str, tuple[Any, tuple[float | None, float | None]]]] = {
    "drop": {"probability": (1.0, (0.0, 1.0)), "burst_frames": (1, (1, 100_000))},
    "delay": {"delay_s": (0.0, (0.0, 1.0)), "jitter_s": (0.0, (0.0, 1.0))},
    "stuck_sensor": {"value": (math.nan, _NONE)},
    "offset": {"offset": (None, _NONE)},
    "gain": {"gain": (None, (-100.0, 100.0))},
    "noise": {"std": (None, (0.0, None))},
    "quantisation": {"step": (None, (1e-12, None))},
    "crc_corruption": {"probability": (1.0, (0.0, 1.0))},
    "counter_freeze": {},
    "counter_skip": {"skip": (1, (1, 14)), "probability": (1.0, (0.0, 1.0))},
    "wrong_length": {"length_bytes": (7, (0, 7))},
    "wrong_data_id": {"data_id": (-1, (0, 255))},
    "babbling": {"rate_hz": (2000.0, (1.0, 20_000.0)), "arbitration_id": (-1, (0, 0x7FF))},
    "valve_stuck": {"voltage_v": (math.nan, (-10.0, 10.0))},
    "valve_reduced_flow": {"flow_factor": (None, (0.0, 1.0))},
    "supply_pressure_loss": {"supply_fraction": (0.0, (0.0, 1.0))},
}
_INTEGER_KEYS = ("burst_frames", "skip", "length_bytes", "data_id", "arbitration_id")


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault (see the module docstring for the kinds and their parameters).

    ``parameters`` holds the kind's keys with their defaults filled in; ``NaN`` (and -1 for
    integers) means "not given": take the value at the fault start, or a random identifier.
    """

    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    channel: str | None = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    seed: int = 1

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; known: {', '.join(FAULT_KINDS)}")
        if not (0.0 <= self.start_s < self.end_s):
            raise ValueError(f"a fault needs 0 <= start_s < end_s, got {self.start_s}, "
                             f"{self.end_s}")
        if (self.kind in SENSOR_KINDS) != (self.channel in CHANNELS):
            raise ValueError(f"{self.kind}: channel {self.channel!r}")
        defaults = {key: default for key, (default, _) in _KEYS[self.kind].items()}
        missing = [key for key, value in {**defaults, **self.parameters}.items() if value is None]
        if missing:
            raise ValueError(f"{self.kind} needs {', '.join(missing)}")
        object.__setattr__(self, "parameters", {**defaults, **self.parameters})

    def active(self, t_s: float) -> bool:
        """True for ``start_s <= t_s < end_s`` (plant time in s)."""
        return self.start_s <= t_s < self.end_s

    def __getitem__(self, key: str) -> float:
        return self.parameters[key]


def faults_from_toml(values: object, source: str | None = None) -> tuple[FaultSpec, ...]:
    """Validate the scenario's ``faults`` array; errors name ``faults[i].key``."""
    if not isinstance(values, list):
        raise ConfigError("faults", values, "must be an array of tables ([[faults]])", source)
    faults = []
    for index, entry in enumerate(values):
        prefix = f"faults[{index}]."
        entry = dict(table(entry, f"faults[{index}]", source))
        kind = choice(entry.pop("kind", None), f"{prefix}kind", FAULT_KINDS, source)
        known = {"start_s", "end_s", "seed", *_KEYS[kind]}
        if kind in SENSOR_KINDS:
            known.add("channel")
        reject_unknown_keys(entry, known, prefix, source)
        start_s = number(entry.pop("start_s", 0.0), f"{prefix}start_s", low=0.0, high=3600.0,
                         source=source)
        end_s = math.inf
        if "end_s" in entry:
            end_s = number(entry.pop("end_s"), f"{prefix}end_s", low=start_s, high=3600.0,
                           low_inclusive=False, source=source)
        seed = integer(entry.pop("seed", index + 1), f"{prefix}seed", low=0, high=2**63,
                       source=source)
        channel = None
        if kind in SENSOR_KINDS:
            channel = choice(entry.pop("channel", None), f"{prefix}channel", CHANNELS, source)
        parameters: dict[str, float] = {}
        for key, (default, (low, high)) in _KEYS[kind].items():
            if key not in entry:
                if default is None:
                    raise ConfigError(f"{prefix}{key}", None, f"required for kind {kind}", source)
                continue
            if key in _INTEGER_KEYS:
                parameters[key] = integer(entry[key], f"{prefix}{key}",
                                          low=None if low is None else int(low),
                                          high=None if high is None else int(high), source=source)
            else:
                parameters[key] = number(entry[key], f"{prefix}{key}", low=low, high=high,
                                         source=source)
        faults.append(FaultSpec(kind, start_s, end_s, channel, parameters, seed))
    return tuple(faults)


@dataclass(frozen=True)
class Delivery:
    """A frame a fault lets through: sent ``delay_s`` after its time, these bytes, this id."""

    delay_s: float
    arbitration_id: int
    data: bytes


class DeliveryQueue:
    """Frames waiting for their delivery time (s, any clock): popped in time order, frames due
    at the same time in the order they were pushed."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Delivery]] = []
        self._sequence = itertools.count()

    def push(self, due_s: float, delivery: Delivery) -> None:
        """Deliver ``delivery`` at ``due_s``."""
        heapq.heappush(self._heap, (due_s, next(self._sequence), delivery))

    def push_period(self, origin_s: float, frames: Sequence[tuple[float, Delivery]]) -> None:
        """Deliver each ``(offset_s, frame)`` of :meth:`FaultInjector.period_frames` at
        ``origin_s + offset_s``."""
        for offset_s, delivery in frames:
            self.push(origin_s + offset_s, delivery)

    def next_due_s(self) -> float | None:
        """Time of the next delivery (``None`` when empty)."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, until_s: float, inclusive: bool = True) -> Iterator[tuple[float, Delivery]]:
        """Every ``(due_s, frame)`` due at or before ``until_s`` (before it if not
        ``inclusive``), in delivery order; frames pushed meanwhile are included."""
        heap = self._heap
        while heap and (heap[0][0] <= until_s if inclusive else heap[0][0] < until_s):
            due_s, _, delivery = heapq.heappop(heap)
            yield due_s, delivery


@dataclass
class _State:
    spec: FaultSpec
    rng: random.Random
    started: bool = False
    held: float = math.nan
    burst_left: int = 0
    counter: int = 0
    """Counter faults: the offset the sender's counter keeps (also after the fault)."""
    babbled: int = 0
    """Babbling: frames sent so far (frame n goes out at start_s + n / rate_hz)."""
    counts: int = 0


class FaultInjector:
    """Applies a fault schedule (pure: plant time passed in, seeded generators).

    Args:
        faults: the schedule.
        sensor_protection: E2E Profile 2 of the sensor frame (to rewrite counter and CRC).
        other_data_ids: the ValveCommand's Data ID list (the default of ``wrong_data_id``).
        identifiers: the DBC's identifiers, half of the random babbling frames use one.
    """

    def __init__(self, faults: Sequence[FaultSpec], sensor_protection: e2e.Profile2,
                 other_data_ids: Sequence[int], identifiers: Sequence[int] = ()) -> None:
        self.faults = tuple(faults)
        self._states = [_State(spec, random.Random(spec.seed)) for spec in self.faults]
        self._profile = sensor_protection
        self._other_ids = tuple(other_data_ids)
        self._identifiers = tuple(identifiers)

    @property
    def has_bus_faults(self) -> bool:
        """Any fault on the bus side (needs a real-time or simulated-time loop)."""
        return any(spec.kind in BUS_KINDS for spec in self.faults)

    def counts(self) -> dict[str, int]:
        """Per fault (``"i:kind"``): frames or periods it acted on so far."""
        return {f"{index}:{state.spec.kind}": state.counts
                for index, state in enumerate(self._states)}

    def _active(self, t_s: float, kinds: tuple[str, ...]) -> list[_State]:
        active = []
        for state in self._states:
            if state.spec.kind in kinds and state.spec.active(t_s):
                active.append(state)
        return active

    # -- sensors ---------------------------------------------------------------------------

    def sensor_values(self, t_s: float, frame: Any) -> Any:
        """``frame`` (a SensorFrame) with the active sensor faults applied, in schedule order."""
        for state in self._active(t_s, SENSOR_KINDS):
            spec = state.spec
            assert spec.channel is not None
            value = float(getattr(frame, spec.channel))
            if spec.kind == "stuck_sensor":
                if not state.started:
                    given = spec["value"]
                    state.held = value if math.isnan(given) else given
                value = state.held
            elif spec.kind == "offset":
                value += spec["offset"]
            elif spec.kind == "gain":
                value *= spec["gain"]
            elif spec.kind == "noise":
                value += state.rng.gauss(0.0, spec["std"])
            else:
                value = round(value / spec["step"]) * spec["step"]
            state.started = True
            state.counts += 1
            frame = dataclasses.replace(frame, **{spec.channel: value})
        return frame

    # -- bus -------------------------------------------------------------------------------

    def transmit(self, t_s: float, arbitration_id: int, data: bytes) -> list[Delivery]:
        """What the bus delivers of the sensor frame ``data`` sent at ``t_s`` ([] if lost)."""
        frame = bytearray(self._counter_faults(t_s, data))
        for state in self._active(t_s, ("crc_corruption", "wrong_length", "wrong_data_id")):
            spec = state.spec
            state.started = True
            if spec.kind == "wrong_data_id":
                counter = e2e.counter_of(frame)
                data_id = int(spec["data_id"])
                if data_id < 0:
                    data_id = self._other_ids[counter]
                frame = bytearray(e2e.Profile2((data_id,) * 16).protect(frame, counter))
            elif spec.kind == "crc_corruption":
                if state.rng.random() >= spec["probability"]:
                    continue
                frame[0] ^= 1 << state.rng.randrange(8)
            else:
                frame = (frame + bytearray(8))[: int(spec["length_bytes"])]
            state.counts += 1
        return self._deliveries(t_s, arbitration_id, bytes(frame))

    def _counter_faults(self, t_s: float, data: bytes) -> bytes:
        """Frozen or skipping E2E counter, CRC recomputed. After the fault the sender goes on
        from where its counter stood (a skip is not undone, a freeze resumes at +1)."""
        for state in self._states:
            spec = state.spec
            if spec.kind not in ("counter_freeze", "counter_skip"):
                continue
            active = spec.active(t_s)
            if not (active or state.started):
                continue
            raw = e2e.counter_of(data)
            if spec.kind == "counter_freeze" and active:
                if not state.started:
                    state.held = raw
                counter = int(state.held)
                state.counter = (counter + 1 - raw) % e2e.COUNTER_MODULO
            elif spec.kind == "counter_freeze":
                counter = (raw + state.counter - 1) % e2e.COUNTER_MODULO
            else:
                if active and state.rng.random() < spec["probability"]:
                    state.counter += int(spec["skip"])
                counter = (raw + state.counter) % e2e.COUNTER_MODULO
            state.started = True
            state.counts += active
            data = self._profile.protect(data, counter)
        return data

    def _deliveries(self, t_s: float, arbitration_id: int, data: bytes) -> list[Delivery]:
        delay_s = 0.0
        for state in self._active(t_s, ("drop", "delay")):
            spec, rng = state.spec, state.rng
            state.started = True
            if spec.kind == "drop":
                if state.burst_left == 0 and rng.random() < spec["probability"]:
                    state.burst_left = int(spec["burst_frames"])
                if state.burst_left > 0:
                    state.burst_left -= 1
                    state.counts += 1
                    return []
            else:
                delay_s += spec["delay_s"] + rng.uniform(0.0, spec["jitter_s"])
                state.counts += 1
        return [Delivery(delay_s, arbitration_id, data)]

    def period_frames(self, t_s: float, period_s: float, arbitration_id: int,
                      data: bytes) -> list[tuple[float, Delivery]]:
        """What goes on the bus in the period starting at plant time ``t_s``: the sensor frame
        as the bus faults let it through and the babbling node's frames, as ``(offset_s,
        frame)`` pairs, offsets in s from the start of the period."""
        frames = [(delivery.delay_s, delivery)
                  for delivery in self.transmit(t_s, arbitration_id, data)]
        frames += [(at_s - t_s, delivery) for at_s, delivery in self.babble(t_s, t_s + period_s)]
        return frames

    def babble(self, t0_s: float, t1_s: float) -> list[tuple[float, Delivery]]:
        """Frames of active babbling nodes sent in ``[t0_s, t1_s)``: ``(t_s, frame)`` pairs."""
        frames: list[tuple[float, Delivery]] = []
        for state in self._states:
            spec, rng = state.spec, state.rng
            if spec.kind != "babbling" or spec.end_s <= t0_s or spec.start_s >= t1_s:
                continue
            rate_hz = spec["rate_hz"]
            first = math.ceil((t0_s - spec.start_s) * rate_hz - 1e-9)
            state.babbled = max(state.babbled, first)
            while True:
                t_s = spec.start_s + state.babbled / rate_hz
                if t_s >= min(t1_s, spec.end_s) - 1e-12:
                    break
                frames.append((t_s, self._random_frame(spec, rng)))
                state.babbled += 1
                state.counts += 1
        frames.sort(key=lambda item: item[0])
        return frames

    def _random_frame(self, spec: FaultSpec, rng: random.Random) -> Delivery:
        identifier = int(spec["arbitration_id"])
        if identifier < 0:
            use_dbc = self._identifiers and rng.random() < 0.5
            identifier = rng.choice(self._identifiers) if use_dbc else rng.randrange(0x800)
        length = rng.randrange(9)
        return Delivery(0.0, identifier, bytes(rng.getrandbits(8) for _ in range(length)))

    # -- valve -----------------------------------------------------------------------------

    def valve_voltage_v(self, t_s: float, commanded_v: float) -> float:
        """The voltage the valve executes for ``commanded_v`` (V) at plant time ``t_s``."""
        voltage_v = commanded_v
        for state in self._active(t_s, VALVE_KINDS):
            spec = state.spec
            if spec.kind == "valve_stuck":
                if not state.started:
                    given = spec["voltage_v"]
                    state.held = voltage_v if math.isnan(given) else given
                voltage_v = state.held
            elif spec.kind == "valve_reduced_flow":
                voltage_v *= spec["flow_factor"]
            elif voltage_v > 0.0:
                voltage_v *= spec["supply_fraction"]
            state.started = True
            state.counts += 1
        return voltage_v


def injector_for(faults: Sequence[FaultSpec], codec: Any) -> FaultInjector | None:
    """The injector of ``faults`` for the DBC of ``codec`` (``None`` when there are none)."""
    if not faults:
        return None
    from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame

    sensor = codec.spec(SensorFrame).e2e
    command = codec.spec(ValveCommandFrame).e2e
    identifiers = [spec.arbitration_id for spec in codec.specs]
    return FaultInjector(faults, sensor, command.data_id_list, identifiers)
