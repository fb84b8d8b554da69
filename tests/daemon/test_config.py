"""Daemon configuration: the example configs load, defaults, and every bad value is named."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneusus_hil.control.parameters import ControllerParameters, NominalModel
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller
from pneusus_hil.daemon.config import (
    DaemonConfig,
    daemon_config_from_mapping,
    load_daemon_config,
)
from pneusus_hil.daemon.safety_gate import SafetyGateSettings
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation import VelocityEstimatorSettings
from pneusus_hil.estimation.model_design import ModelBasedEstimatorSettings
from pneusus_hil.estimation.static_pressure import StaticPressureSettings

REPOSITORY = Path(__file__).resolve().parents[2]
EXAMPLES = REPOSITORY / "deploy" / "config"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "daemon.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_ecu_example() -> None:
    config = load_daemon_config(EXAMPLES / "ecu.toml")
    assert (config.bus.interface, config.bus.channel, config.bus.bitrate_bit_s) == (
        "socketcan", "can0", 500_000,
    )
    assert config.daemon.dbc_path == EXAMPLES / "pneusus.dbc"  # next to the installed file
    assert config.daemon.rate_hz == 500 and config.daemon.controller == "proposed_road"
    assert not config.daemon.auto_engage
    assert config.daemon.valid_periods_to_recover == 50
    assert config.telemetry.kind == "off" and config.log.candump_path is None
    assert config.source == str(EXAMPLES / "ecu.toml")


def test_hil_bench_example() -> None:
    config = load_daemon_config(EXAMPLES / "hil-bench.toml")
    assert config.bus.interface == "socketcan" and config.daemon.auto_engage
    assert config.telemetry.kind == "file"
    assert config.telemetry.path == Path("/var/lib/pneusus-hil/bench.rrd")
    assert config.log.candump_path == Path("/var/log/pneusus-hil/bench-candump.log")


def test_ci_example_points_at_the_repository_dbc() -> None:
    config = load_daemon_config(EXAMPLES / "ci.toml")
    assert (config.bus.interface, config.bus.channel, config.bus.port) == (
        "udp_multicast", "239.74.163.2", 43113,
    )
    assert config.daemon.dbc_path == REPOSITORY / "dbc" / "pneusus.dbc"
    assert config.log.candump_path == REPOSITORY / "out" / "ci" / "candump.log"
    config.check_paths()  # the DBC exists
    assert config.bus.description == "udp_multicast 239.74.163.2:43113"


def test_empty_file_gives_the_documented_defaults(tmp_path: Path) -> None:
    config = load_daemon_config(_write(tmp_path, ""))
    assert config == DaemonConfig(source=str(tmp_path / "daemon.toml"))
    assert config.bus.interface == "loopback" and config.bus.bitrate_bit_s == 500_000
    assert config.daemon.dbc_path is None and config.daemon.rate_hz == 500
    assert config.daemon.period_s == 0.002
    assert config.daemon.controller == "proposed" and not config.daemon.auto_engage
    assert config.daemon.valid_periods_to_recover == 10
    assert config.daemon.sensor_timeout_periods == 3.0
    assert config.safety == SafetyGateSettings(10.0, 5000.0)
    assert config.validator == VelocityEstimatorSettings()
    assert config.estimator == ModelBasedEstimatorSettings.from_nominal(NominalModel())
    assert config.static_pressure == StaticPressureSettings()  # zero: the paper corner
    assert config.static_pressure.mode == "zero"
    assert config.telemetry.kind == "off" and config.telemetry.memory_limit == "1GB"
    assert config.state_machine.valid_periods_to_recover == 10
    config.check_paths()  # nothing to check: the shipped DBC is the CAN layer's default


@pytest.mark.parametrize("rate_hz", [200, 500, 1000])
def test_every_allowed_rate(rate_hz: int) -> None:
    config = daemon_config_from_mapping({"daemon": {"rate_hz": rate_hz}})
    assert config.daemon.rate_hz == rate_hz


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_every_controller_name(controller: str) -> None:
    assert daemon_config_from_mapping({"daemon": {"controller": controller}}).daemon.controller == (
        controller
    )


def test_controller_names_are_the_issue_list() -> None:
    assert set(CONTROLLER_NAMES) == {
        "passive", "backstepping", "cfc", "ppf", "proposed", "proposed_paper_literal", "skyhook",
        "lqr", "proposed_road",
    }


@pytest.mark.parametrize(
    ("interface", "channel"),
    [
        ("socketcan", "vcan0"),
        ("socketcan", "can0"),
        ("udp_multicast", "239.74.163.2"),
        ("udp_multicast", "ff15::1"),
        ("loopback", "127.0.0.1"),
        ("loopback", "::1"),
        ("loopback", "localhost"),
        ("virtual", "test-bus"),
    ],
)
def test_valid_channels(interface: str, channel: str) -> None:
    config = daemon_config_from_mapping({"bus": {"interface": interface, "channel": channel}})
    assert config.bus.channel == channel
    assert config.bus.resolved_channel == channel


def test_state_machine_settings_follow_the_daemon_table() -> None:
    config = daemon_config_from_mapping(
        {"daemon": {"auto_engage": True, "valid_periods_to_recover": 7}}
    )
    assert config.state_machine.auto_engage and config.state_machine.valid_periods_to_recover == 7


def test_limits_that_are_allowed_exactly() -> None:
    config = daemon_config_from_mapping(
        {
            "daemon": {"sensor_timeout_periods": 1.5, "valid_periods_to_recover": 1},
            "safety": {"voltage_limit_v": 10.0, "rate_limit_v_s": 1e6},
            "bus": {"port": 65535, "bitrate_bit_s": 1_000_000},
        }
    )
    assert config.daemon.sensor_timeout_periods == 1.5
    assert config.safety.rate_limit_v_s == 1e6 and config.bus.port == 65535


def test_telemetry_url_and_spawn() -> None:
    url = daemon_config_from_mapping(
        {"telemetry": {"sink": "url", "url": "rerun+http://127.0.0.1:9876/proxy"}}
    )
    assert url.telemetry.url == "rerun+http://127.0.0.1:9876/proxy"
    spawn = daemon_config_from_mapping({"telemetry": {"sink": "spawn", "memory_limit": "25%"}})
    assert spawn.telemetry.memory_limit == "25%"


def test_relative_paths_are_taken_from_the_config_directory(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "daemon.toml"
    path.write_text(
        '[daemon]\ndbc = "../matrix.dbc"\n[log]\ncandump = "logs/bus.log"\n'
        '[telemetry]\nsink = "file"\npath = "/abs/run.rrd"\n',
        encoding="utf-8",
    )
    config = load_daemon_config(path)
    assert config.daemon.dbc_path == tmp_path / "matrix.dbc"
    assert config.log.candump_path == tmp_path / "sub" / "logs" / "bus.log"
    assert config.telemetry.path == Path("/abs/run.rrd")


def test_missing_dbc_is_named_by_check_paths(tmp_path: Path) -> None:
    config = load_daemon_config(_write(tmp_path, '[daemon]\ndbc = "missing.dbc"\n'))
    with pytest.raises(ConfigError) as error:
        config.check_paths()
    assert error.value.field == "daemon.dbc"
    assert str(tmp_path / "daemon.toml") in str(error.value)
    assert "missing.dbc" in str(error.value) and "no such file" in str(error.value)


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as missing:
        load_daemon_config(tmp_path / "absent.toml")
    assert missing.value.field == "file"
    with pytest.raises(ConfigError) as malformed:
        load_daemon_config(_write(tmp_path, "[bus\n"))
    assert malformed.value.field == "file" and "not valid TOML" in str(malformed.value)


BAD_VALUES = [
    ('[bus]\ninterface = "can"', "bus.interface", "socketcan"),
    ("[bus]\ninterface = 1", "bus.interface", "allowed"),
    ('[bus]\ninterface = "socketcan"\nchannel = "can 0"', "bus.channel", "device name"),
    ('[bus]\ninterface = "socketcan"\nchannel = "a_very_long_name0"', "bus.channel", "device"),
    ('[bus]\ninterface = "udp_multicast"\nchannel = "10.0.0.1"', "bus.channel", "multicast"),
    ('[bus]\ninterface = "udp_multicast"\nchannel = "group"', "bus.channel", "multicast"),
    ('[bus]\ninterface = "loopback"\nchannel = "192.168.1.2"', "bus.channel", "loopback host"),
    ('[bus]\ninterface = "virtual"\nchannel = ""', "bus.channel", "non-empty"),
    ("[bus]\nchannel = 0", "bus.channel", "string"),
    ("[bus]\nport = 0", "bus.port", "1, 65535"),
    ("[bus]\nport = 65536", "bus.port", "1, 65535"),
    ('[bus]\nport = "43113"', "bus.port", "integer"),
    ("[bus]\nbitrate_bit_s = 0", "bus.bitrate_bit_s", "500000"),
    ("[bus]\nbitrate_bit_s = 500001", "bus.bitrate_bit_s", "1000000"),
    ("[bus]\nbitrate_bit_s = true", "bus.bitrate_bit_s", "125000"),
    ("[bus]\nbaud = 500000", "bus.baud", "unknown field"),
    ("[daemon]\nrate_hz = 250", "daemon.rate_hz", "200, 500, 1000"),
    ("[daemon]\nrate_hz = 0", "daemon.rate_hz", "200, 500, 1000"),
    ("[daemon]\nrate_hz = true", "daemon.rate_hz", "200, 500, 1000"),
    ('[daemon]\ncontroller = "pid"', "daemon.controller", "proposed_paper_literal"),
    ('[daemon]\nauto_engage = "yes"', "daemon.auto_engage", "true or false"),
    ("[daemon]\nvalid_periods_to_recover = 0", "daemon.valid_periods_to_recover", "[1, 100000]"),
    ("[daemon]\nvalid_periods_to_recover = 2.5", "daemon.valid_periods_to_recover", "integer"),
    ("[daemon]\nsensor_timeout_periods = 3.01", "daemon.sensor_timeout_periods", "<= 3"),
    ("[daemon]\nsensor_timeout_periods = 4", "daemon.sensor_timeout_periods", "<= 3"),
    ("[daemon]\nsensor_timeout_periods = 1.49", "daemon.sensor_timeout_periods", ">= 1.5"),
    ("[daemon]\nsensor_timeout_periods = nan", "daemon.sensor_timeout_periods", "finite"),
    ("[daemon]\ndbc = 5", "daemon.dbc", "string"),
    ('[daemon]\ndbc = "a\\u0000b.dbc"', "daemon.dbc", "NUL"),
    ("[daemon]\nperiod_s = 0.002", "daemon.period_s", "unknown field"),
    ("[safety]\nvoltage_limit_v = 0", "safety.voltage_limit_v", "> 0"),
    ("[safety]\nvoltage_limit_v = 10.000001", "safety.voltage_limit_v", "<= 10"),
    ("[safety]\nvoltage_limit_v = -1", "safety.voltage_limit_v", "> 0"),
    ("[safety]\nvoltage_limit_v = inf", "safety.voltage_limit_v", "finite"),
    ("[safety]\nvoltage_limit_v = nan", "safety.voltage_limit_v", "finite"),
    ('[safety]\nvoltage_limit_v = "10"', "safety.voltage_limit_v", "number"),
    ("[safety]\nrate_limit_v_s = 0", "safety.rate_limit_v_s", "> 0"),
    ("[safety]\nrate_limit_v_s = 1.1e6", "safety.rate_limit_v_s", "<= 1e+06"),
    ("[safety]\nclamp_v = 5", "safety.clamp_v", "unknown field"),
    ("[validator]\nbody_jerk_psd_m2_s5 = 0", "validator.body_jerk_psd_m2_s5", ">= 1e-06"),
    ("[validator]\nbody_jerk = 1", "validator.body_jerk", "unknown field"),
    ("[estimator]\nsprung_mass_kg = 10", "estimator.sprung_mass_kg", ">= 50"),
    ("[estimator]\nfilter_order = 9", "estimator.filter_order", "integer in [0, 6]"),
    ("[estimator]\nbody_jerk_psd_m2_s5 = 1", "estimator.body_jerk_psd_m2_s5", "unknown field"),
    ('[static_pressure]\nmode = "guess"', "static_pressure.mode", "zero, estimated"),
    ("[static_pressure]\ntime_constant_s = 0", "static_pressure.time_constant_s", ">= 0.001"),
    ("[static_pressure]\nmass_kg = 550", "static_pressure.mass_kg", "unknown field"),
    ('[telemetry]\nsink = "grpc"', "telemetry.sink", "off, file, url, spawn"),
    ('[telemetry]\nsink = "file"', "telemetry.path", "required"),
    ('[telemetry]\nsink = "file"\npath = ""', "telemetry.path", "required"),
    ('[telemetry]\nsink = "file"\npath = "run.txt"', "telemetry.path", ".rrd"),
    ('[telemetry]\nsink = "url"', "telemetry.url", "required"),
    ('[telemetry]\nsink = "url"\nurl = "http://x:9876"', "telemetry.url", "rerun+http"),
    ("[telemetry]\nurl = 9876", "telemetry.url", "string"),
    ('[telemetry]\nmemory_limit = "lots"', "telemetry.memory_limit", "2GB"),
    ('[telemetry]\nviewer = "x"', "telemetry.viewer", "unknown field"),
    ("[controller]\nk1 = 0", "controller.k1", ">= 1e-06"),
    ("[controller]\ndeflection_balance_width_m = 0", "controller.deflection_balance_width_m",
     ">= 0.0001"),
    ("[controller.proposed_road]\nfeed_forward_guard_travel_m = 3",
     "controller.proposed_road.feed_forward_guard_travel_m", "<= 1"),
    ("[controller.proposed_road]\nguard = 1", "controller.proposed_road.guard", "unknown field"),
    ("[controller]\ngain = 1", "controller.gain", "unknown field"),
    ('[log]\ncandump = "bus.txt"', "log.candump", ".log"),
    ('[log]\nblf = "bus.blf"', "log.blf", "unknown field"),
    ("bus = 5", "bus", "table"),
    ("[can]\ninterface = 'socketcan'", "can", "unknown field"),
    ("rate_hz = 500", "rate_hz", "unknown field"),
]


@pytest.mark.parametrize(("text", "field", "allowed_part"), BAD_VALUES)
def test_bad_values_name_file_field_value_and_allowed(
    tmp_path: Path, text: str, field: str, allowed_part: str
) -> None:
    path = _write(tmp_path, text + "\n")
    with pytest.raises(ConfigError) as error:
        load_daemon_config(path)
    assert error.value.field == field
    assert error.value.source == str(path)
    message = str(error.value)
    assert message.startswith(f"{path}: {field} = ")
    assert allowed_part in message


def test_static_pressure_table_reaches_the_core(tmp_path: Path) -> None:
    from pneusus_hil.daemon.service import core_settings_from

    config = load_daemon_config(_write(tmp_path, (
        '[static_pressure]\nmode = "estimated"\nbellow_area_m2 = 0.005\n'
        "spring_force_at_ride_height_n = 3500\ntime_constant_s = 0.1\n")))
    assert config.static_pressure == StaticPressureSettings(
        mode="estimated", bellow_area_m2=0.005, spring_force_at_ride_height_n=3500.0,
        time_constant_s=0.1)
    assert core_settings_from(config).static_pressure == config.static_pressure


def test_controller_table_reaches_every_controller_the_core_builds(tmp_path: Path) -> None:
    """``[controller]`` is a scenario file's controller table: the daemon's controllers (the
    selected one and the switchable ones) use it, not the defaults."""
    from pneusus_hil.can.codec import Codec
    from pneusus_hil.daemon.core import DaemonCore
    from pneusus_hil.daemon.service import core_settings_from

    config = load_daemon_config(_write(tmp_path, (
        '[daemon]\ncontroller = "proposed_road"\n'
        "[controller.proposed_road]\nfeed_forward_guard_rho_inf = 0.0\nk3 = 4.0\n"
        "[controller.skyhook]\nskyhook_damping_n_s_m = 2500.0\n")))
    road = config.controller.proposed_road
    assert (road.feed_forward_guard_rho_inf, road.k3) == (0.0, 4.0)
    assert config.controller.skyhook.skyhook_damping_n_s_m == 2500.0
    settings = core_settings_from(config)
    assert settings.controller_parameters == config.controller
    core = DaemonCore(settings, Codec.from_dbc())
    assert core.controller.parameters.proposed_road.k3 == 4.0
    for controller in core.controllers.values():  # each as the registry builds it from the table
        expected = make_controller(controller.name, config.controller, 500.0)
        assert controller.parameters == expected.parameters, controller.name
    assert load_daemon_config(_write(tmp_path, "")).controller == ControllerParameters()


def test_emulator_table_is_reserved_not_validated() -> None:
    config = daemon_config_from_mapping({"emulator": {"anything": 1}})
    assert config == DaemonConfig()
