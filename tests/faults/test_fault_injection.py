"""Fault schedule from the scenario TOML and what each fault kind does (pure, seeded)."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import can
import pytest

from plant_emulator.core import EmulatorCore
from plant_emulator.faults import FAULT_KINDS, Delivery, FaultSpec, injector_for
from plant_emulator.service import _Outbox
from pneusus_hil.can import e2e
from pneusus_hil.can.codec import Codec, FramePacker
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.scenario import load_scenario, paper_scenario

CODEC = Codec.from_dbc()
SENSOR = CODEC.spec(SensorFrame)
PROFILE = SENSOR.e2e
COMMAND_PROFILE = CODEC.spec(ValveCommandFrame).e2e
REPO = Path(__file__).resolve().parents[2]
FRAME = SensorFrame(0.01, -0.002, 1500.0)


def injector(*faults: FaultSpec):
    result = injector_for(faults, CODEC)
    assert result is not None
    return result


def frames(count: int) -> list[bytes]:
    packer = FramePacker(CODEC)
    return [bytes(packer.pack(FRAME).data) for _ in range(count)]


def spec(kind: str, start_s: float = 1.0, end_s: float = 2.0, channel: str | None = None,
         seed: int = 1, **parameters: float) -> FaultSpec:
    return FaultSpec(kind, start_s, end_s, channel, parameters, seed)


# --- the TOML schedule ------------------------------------------------------------------------


SCENARIO = """
name = "faulty"
duration_s = 2.0

[[faults]]
kind = "drop"
start_s = 0.5
end_s = 0.7
probability = 0.3
burst_frames = 2

[[faults]]
kind = "offset"
channel = "body_height_m"
offset = 0.002
start_s = 1.0

[[faults]]
kind = "valve_reduced_flow"
flow_factor = 0.5
seed = 42
"""


def test_a_scenario_file_schedules_several_faults(tmp_path: Path) -> None:
    path = tmp_path / "faulty.toml"
    path.write_text(SCENARIO)
    scenario = load_scenario(path)
    drop, offset, valve = scenario.faults
    assert (drop.kind, drop.start_s, drop.end_s, drop["probability"], drop["burst_frames"]) == (
        "drop", 0.5, 0.7, 0.3, 2)
    assert drop.seed == 1 and valve.seed == 42
    assert (offset.channel, offset["offset"], offset.end_s) == ("body_height_m", 0.002, math.inf)
    assert valve.active(0.0) and valve.active(1e9)
    assert not drop.active(0.49) and drop.active(0.5) and not drop.active(0.7)
    assert paper_scenario().faults == ()


@pytest.mark.parametrize(("toml", "field", "allowed"), [
    ('faults = {kind = "drop"}', "faults", "array of tables"),
    ('[[faults]]\nkind = "explode"', "faults[0].kind", "allowed: stuck_sensor"),
    ('[[faults]]\nkind = "offset"\noffset = 1.0', "faults[0].channel", "body_height_m"),
    ('[[faults]]\nkind = "offset"\nchannel = "body_height_m"', "faults[0].offset",
     "required"),
    ('[[faults]]\nkind = "drop"\nprobability = 1.5', "faults[0].probability", "<= 1"),
    ('[[faults]]\nkind = "drop"\nstart_s = 2.0\nend_s = 1.0', "faults[0].end_s", "> 2"),
    ('[[faults]]\nkind = "drop"\nchannel = "body_height_m"', "faults[0].channel",
     "unknown field"),
    ('[[faults]]\nkind = "wrong_length"\nlength_bytes = 8', "faults[0].length_bytes",
     "integer in [0, 7]"),
    ('[[faults]]\nkind = "counter_skip"\nskip = 1.5', "faults[0].skip", "integer"),
    ('[[faults]]\nkind = "drop"\n[[faults]]\nkind = "noise"\nchannel = "x"',
     "faults[1].channel", "allowed"),
])
def test_a_bad_fault_is_one_error_naming_the_field(tmp_path: Path, toml: str, field: str,
                                                   allowed: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(toml + "\n")
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    assert caught.value.field == field and allowed in str(caught.value)
    assert str(path) in str(caught.value)


def test_every_kind_has_a_valid_minimal_spec() -> None:
    required = {"offset": {"offset": 1.0}, "gain": {"gain": 2.0}, "noise": {"std": 1.0},
                "quantisation": {"step": 1.0}, "valve_reduced_flow": {"flow_factor": 0.5}}
    for kind in FAULT_KINDS:
        channel = "body_height_m" if kind in ("stuck_sensor", "offset", "gain", "noise",
                                              "quantisation") else None
        assert FaultSpec(kind, 0.0, 1.0, channel, required.get(kind, {})).kind == kind
    with pytest.raises(ValueError, match="start_s < end_s"):
        FaultSpec("drop", 1.0, 1.0)
    with pytest.raises(ValueError, match="needs gain"):
        FaultSpec("gain", 0.0, 1.0, "body_height_m")
    with pytest.raises(ValueError, match="unknown fault kind"):
        FaultSpec("explode")
    with pytest.raises(ValueError, match="channel"):
        FaultSpec("drop", channel="body_height_m")
    assert injector(spec("drop")).has_bus_faults
    assert not injector(spec("valve_stuck"), spec("noise", channel="body_height_m",
                                                  std=1.0)).has_bus_faults


def test_unknown_table_fields_still_fail_and_faults_is_a_known_top_level_key(
    tmp_path: Path,
) -> None:
    path = tmp_path / "s.toml"
    path.write_text('fault = []\n')
    with pytest.raises(ConfigError, match="faults"):
        load_scenario(path)


# --- sensor faults --------------------------------------------------------------------------


def test_sensor_faults_act_only_in_their_window_and_in_order() -> None:
    faults = injector(
        spec("stuck_sensor", channel="body_height_m"),
        spec("offset", channel="wheel_height_m", offset=0.001),
        spec("gain", channel="bellow_pressure_pa", gain=2.0),
        spec("quantisation", 1.0, 3.0, channel="wheel_height_m", step=0.004),
    )
    assert faults.sensor_values(0.5, FRAME) == FRAME
    first = faults.sensor_values(1.0, FRAME)
    assert first.body_height_m == 0.01
    assert first.wheel_height_m == pytest.approx(round((-0.002 + 0.001) / 0.004) * 0.004)
    assert first.bellow_pressure_pa == 3000.0
    later = faults.sensor_values(1.5, SensorFrame(0.05, 0.0, 10.0))
    assert later.body_height_m == 0.01  # stuck at the value of the fault start
    assert faults.sensor_values(2.5, FRAME).wheel_height_m == 0.0  # only the step is left
    assert faults.sensor_values(3.0, FRAME) == FRAME


def test_noise_is_seeded_and_has_its_standard_deviation() -> None:
    def draws(seed: int) -> list[float]:
        faults = injector(spec("noise", 0.0, 10.0, channel="body_height_m", seed=seed,
                               std=0.001))
        return [faults.sensor_values(k * 0.002, FRAME).body_height_m - 0.01
                for k in range(4000)]

    assert draws(3) == draws(3) and draws(3) != draws(4)
    values = draws(3)
    rms = math.sqrt(sum(value * value for value in values) / len(values))
    assert rms == pytest.approx(0.001, rel=0.05)


def test_stuck_sensor_with_a_given_value() -> None:
    faults = injector(spec("stuck_sensor", channel="bellow_pressure_pa", value=-5000.0))
    assert faults.sensor_values(1.2, FRAME).bellow_pressure_pa == -5000.0


def test_the_emulator_core_sends_faulty_values_and_executes_faulty_valves() -> None:
    scenario = paper_scenario()
    plain = EmulatorCore(scenario, 0.002, CODEC, duration_s=0.1)
    faulty = EmulatorCore(scenario, 0.002, CODEC, duration_s=0.1, faults=injector(
        spec("offset", 0.0, 1.0, channel="body_height_m", offset=-0.4),
        spec("valve_stuck", 0.0, 1.0, voltage_v=10.0),
    ))
    assert faulty.sensor_frame().body_height_m == -0.32767  # clipped to the sensor range
    assert plain.sensor_frame().body_height_m == 0.05
    for core in (plain, faulty):
        for _ in range(10):
            core.advance()  # no command: 0 V commanded
    assert faulty.series()["valve_voltage_v"].tolist() == [0.0] * 10  # recorded: commanded
    assert faulty.state[4] > plain.state[4] + 1000.0  # executed: 10 V filled the bellow


# --- bus faults ---------------------------------------------------------------------------------


def test_drop_with_bursts_is_seeded() -> None:
    faults = injector(spec("drop", 0.0, 10.0, probability=0.1, burst_frames=3, seed=5))
    lost = [not faults.transmit(k * 0.002, SENSOR.arbitration_id, data)
            for k, data in enumerate(frames(3000))]
    runs = "".join("x" if item else "." for item in lost).split(".")
    assert all(len(run) % 3 == 0 for run in runs)  # bursts of 3 (back to back possible)
    assert 0.15 < sum(lost) / len(lost) < 0.35  # 3 p / (1 + 2 p) = 0.25 expected
    again = injector(spec("drop", 0.0, 10.0, probability=0.1, burst_frames=3, seed=5))
    assert [not again.transmit(k * 0.002, 0x100, d) for k, d in enumerate(frames(3000))] == lost


def test_outside_its_window_a_frame_passes_unchanged() -> None:
    faults = injector(spec("drop"), spec("crc_corruption"), spec("wrong_length"))
    data = frames(1)[0]
    assert faults.transmit(0.5, 0x100, data) == [Delivery(0.0, 0x100, data)]
    assert faults.transmit(1.5, 0x100, data) == []


def test_delay_and_jitter() -> None:
    faults = injector(spec("delay", delay_s=0.001, jitter_s=0.002))
    delays = [faults.transmit(1.5, 0x100, data)[0].delay_s for data in frames(500)]
    assert min(delays) >= 0.001 and max(delays) <= 0.003
    assert max(delays) - min(delays) > 0.0015


def test_crc_corruption_flips_one_bit_of_the_crc() -> None:
    faults = injector(spec("crc_corruption", probability=1.0))
    for data in frames(50):
        (out,) = faults.transmit(1.5, 0x100, data)
        assert out.data[1:] == data[1:]
        assert bin(out.data[0] ^ data[0]).count("1") == 1
        assert not PROFILE.crc_is_valid(out.data)


def test_crc_corruption_with_a_probability_spares_some_frames() -> None:
    faults = injector(spec("crc_corruption", probability=0.5, seed=3))
    intact = [PROFILE.crc_is_valid(faults.transmit(1.5, 0x100, data)[0].data)
              for data in frames(400)]
    assert 150 < sum(intact) < 250


def test_counter_freeze_holds_the_counter_with_a_valid_crc_then_resumes() -> None:
    faults = injector(spec("counter_freeze", 1.0, 1.1))
    times = [0.9, 0.95, 1.0, 1.02, 1.04, 1.06, 1.1, 1.12]
    out = [faults.transmit(t, 0x100, data)[0].data for t, data in zip(times, frames(8),
                                                                     strict=True)]
    counters = [e2e.counter_of(data) for data in out]
    assert counters == [1, 2, 3, 3, 3, 3, 4, 5]
    assert all(PROFILE.crc_is_valid(data) for data in out)


def test_counter_skip_advances_the_counter_and_the_skip_is_kept() -> None:
    faults = injector(spec("counter_skip", 1.0, 1.03, skip=2))
    times = [0.99, 1.0, 1.01, 1.02, 1.03, 1.04]
    out = [faults.transmit(t, 0x100, data)[0].data for t, data in zip(times, frames(6),
                                                                     strict=True)]
    deltas = [e2e.counter_delta(e2e.counter_of(a), e2e.counter_of(b))
              for a, b in itertools.pairwise(out)]
    assert deltas == [3, 3, 3, 1, 1]
    assert all(PROFILE.crc_is_valid(data) for data in out)


def test_wrong_length_and_wrong_data_id() -> None:
    data = frames(1)[0]
    (short,) = injector(spec("wrong_length", length_bytes=3)).transmit(1.5, 0x100, data)
    assert short.data == data[:3]
    (masked,) = injector(spec("wrong_data_id")).transmit(1.5, 0x100, data)
    assert not PROFILE.crc_is_valid(masked.data)
    assert COMMAND_PROFILE.crc_is_valid(masked.data)  # protected as if it were a command
    (given,) = injector(spec("wrong_data_id", data_id=0x99)).transmit(1.5, 0x100, data)
    assert e2e.Profile2((0x99,) * 16).crc_is_valid(given.data)


def test_babbling_floods_at_its_rate() -> None:
    faults = injector(spec("babbling", 1.0, 1.1, rate_hz=2000.0, seed=9))
    sent = []
    for k in range(60):
        sent += faults.babble(0.98 + k * 0.002, 0.98 + (k + 1) * 0.002)
    assert len(sent) == 200
    assert all(1.0 <= t_s < 1.1 for t_s, _ in sent)
    identifiers = {delivery.arbitration_id for _, delivery in sent}
    assert len(identifiers) > 50 and 0x100 in identifiers
    assert {len(delivery.data) for _, delivery in sent} == set(range(9))
    aimed = injector(spec("babbling", 1.0, 1.1, rate_hz=100.0, arbitration_id=0x180))
    assert {d.arbitration_id for _, d in aimed.babble(0.0, 5.0)} == {0x180}


# --- valve faults ---------------------------------------------------------------------------------


def test_valve_faults() -> None:
    stuck = injector(spec("valve_stuck"))
    assert stuck.valve_voltage_v(0.5, 3.0) == 3.0
    assert stuck.valve_voltage_v(1.0, -4.0) == -4.0
    assert stuck.valve_voltage_v(1.5, 9.0) == -4.0  # stuck at the command of the start
    assert stuck.valve_voltage_v(2.0, 9.0) == 9.0
    assert injector(spec("valve_reduced_flow", flow_factor=0.25)).valve_voltage_v(1.5, 8.0) == 2.0
    supply = injector(spec("supply_pressure_loss"))
    assert supply.valve_voltage_v(1.5, 8.0) == 0.0  # nothing to fill from
    assert supply.valve_voltage_v(1.5, -8.0) == -8.0  # the exhaust still works
    partial = injector(spec("supply_pressure_loss", supply_fraction=0.5))
    assert partial.valve_voltage_v(1.5, 8.0) == 4.0
    assert stuck.counts() == {"0:valve_stuck": 2}


# --- the emulator process -------------------------------------------------------------------------


def test_realtime_outbox_sends_each_frame_when_it_is_due() -> None:
    now = [0.0]
    core = EmulatorCore(paper_scenario(), 0.002, CODEC, duration_s=0.1, faults=injector(
        spec("delay", 0.0, 1.0, delay_s=0.0015), spec("babbling", 0.0, 1.0, rate_hz=1000.0,
                                                        arbitration_id=0x7FF)))
    outbox = _Outbox(lambda: now[0])
    sender = can.Bus(interface="virtual", channel="faults-outbox")
    receiver = can.Bus(interface="virtual", channel="faults-outbox")
    try:
        outbox.schedule(core, FramePacker(CODEC).pack(core.sensor_frame()))
        outbox.flush(sender)
        first = receiver.recv(timeout=0.1)
        assert first is not None and first.arbitration_id == 0x7FF  # the babbler at t = 0
        assert receiver.recv(timeout=0.0) is None
        assert outbox.next_due_s() == 0.001  # the babbler's second frame of the period
        now[0] = 0.0015
        outbox.flush(sender)
        received = [receiver.recv(timeout=0.1), receiver.recv(timeout=0.1)]
        assert [m.arbitration_id for m in received if m] == [0x7FF, SENSOR.arbitration_id]
        assert outbox.next_due_s() is None
    finally:
        sender.shutdown()
        receiver.shutdown()


@pytest.mark.slow
def test_lockstep_refuses_bus_faults_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "drops.toml"
    path.write_text('[[faults]]\nkind = "drop"\nprobability = 0.1\n')
    result = subprocess.run(
        [sys.executable, "-m", "pneusus_hil.cli.emulator", "--scenario", str(path),
         "--timing", "lockstep", "--interface", "virtual"],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--timing realtime" in lines[0]


@pytest.mark.slow
def test_the_example_fault_scenario_loads_and_runs_on_the_bench() -> None:
    from pneusus_hil.faults.bench import run_back_to_back

    scenario = load_scenario(REPO / "scenarios" / "faults.toml")
    assert [fault.kind for fault in scenario.faults] == [
        "drop", "drop", "noise", "babbling", "valve_reduced_flow"]
    run = run_back_to_back(scenario, duration_s=4.1)
    assert run.core.counters.held_periods > 0
    assert run.core.state_machine.safe_entries >= 1  # the 20 ms outage
