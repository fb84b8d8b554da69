"""Configuration of ``pneusus-hil run``: frozen dataclasses loaded from one TOML file.

Schema (every table and field is optional; the defaults are shown)::

    [bus]
    interface = "loopback"        # socketcan | udp_multicast | loopback | virtual
    channel = <per interface>     # socketcan: device (vcan0); udp_multicast: group
                                  # (239.74.163.2); loopback: host (127.0.0.1); virtual: name
    port = <per interface>        # udp_multicast 43113, loopback 54701; 1..65535
    bitrate_bit_s = 500000        # 125000 | 250000 | 500000 | 1000000 (set on the device with
                                  # deploy/setup-can0.sh; used here for the bus budget)
    receive_filter = true         # receive only the frames the daemon consumes
                                  # (DAEMON_RECEIVES: sensor, its authentication, request); in
                                  # the kernel on socketcan, in the broker on loopback
    [daemon]
    dbc = <the DBC shipped with pneusus-hil>
    rate_hz = 500                 # 200 | 500 | 1000
    controller = "proposed"       # passive | backstepping | cfc | ppf | proposed |
                                  # proposed_paper_literal | skyhook | lqr | proposed_road
    auto_engage = false           # engage without a supervisor enable request
    valid_periods_to_recover = 10 # 1..100000 consecutive good periods: INIT/SAFE -> STANDBY
    sensor_timeout_periods = 3.0  # 1.5..3 periods without a sensor frame -> stale -> SAFE
    bridge_limit_periods = 0      # 0..6: while the road model says it is safe, bridge up to
                                  # this many missing frames on the model-based prediction;
                                  # then SAFE (the monitor's timeout, limit + 1, is the hard
                                  # stop). 0: no bridging beyond the 2-period hold
    bridge_road_class = "B"       # A..E: the roughest ISO 8608 road the bridge is allowed on
    [safety]
    voltage_limit_v = 10.0        # (0, 10] V, the valve command range of the DBC
    rate_limit_v_s = 5000.0       # (0, 1e6] V/s (see pneusus_hil.daemon.safety_gate)
    [security]                    # supervisor-request authentication (pneusus_hil.can.secoc)
    key_path = ""                 # AES-128 key file, not accessible to other users; "" = no
                                  # key: every supervisor request is rejected
    freshness_path = ""           # latest accepted freshness value; required with key_path
    verify_attempts = 4           # 1..256 freshness candidates per request (gap 256 each)
    authenticate_sensor_frames = false   # accept a sensor frame only with its
                                  # SensorAuthentication frame (MAC, freshness); needs key_path
                                  # and frame_freshness_path. Costs 13.5 % of 500 kbit/s at
                                  # 500 Hz (pneusus-hil dbc-report); the corner must send them
    authenticate_valve_commands = false  # send a CommandAuthentication frame after every
                                  # command (the corner verifies them); needs key_path. Both on
                                  # at 500 Hz: 57 % of 500 kbit/s, over the 50 % budget: 1 Mbit/s
    frame_freshness_path = ""     # lease of the latest accepted sensor freshness (rewritten at
                                  # most once a second); required with authenticate_sensor_frames
    [estimator]                   # the model-based Kalman filter that runs (ModelBasedEstimator-
                                  # Settings, pneusus_hil.estimation.model_based); defaults: the
                                  # controllers' nominal model, e.g.
    sprung_mass_kg = 550.0        # the nominal mass (not estimated; the disturbance carries
                                  # the rest), and the other model fields of that class
    road_jerk_psd_m2_s5 = 50.0    # noise intensities: the smooth road's jerk; also
                                  # body_disturbance_rate_psd_m2_s5
    body_filter_bandwidth_rad_s = 50.0  # the lag filter: also wheel_filter_bandwidth_rad_s,
                                  # filter_order, *_filtered_height_variance_m2
    road_class = "adaptive"       # adaptive | smooth | A | B | C | D | E (ISO 8608 class)
    speed_m_s = 20.0              # vehicle speed: the rough road's band, a fixed class's
                                  # intensity, the adaptive levels (half classes at this speed)
    road_adaptation_time_s = 0.2  # averaging of the wheel prediction error the level follows
                                  # (and the other road_*, rough_*, saturated_*, pressure_sensor_*
                                  # fields of that class; all SI, bounds checked)
    bump_stop_stiffness_n_m = 0.0 # the corner's bump stops, a known force in the model (also
                                  # bump_stop_cubic_stiffness_n_m3, compression_stop_gap_m,
                                  # rebound_stop_gap_m); none named here: [static_pressure]'s
                                  # with mode = "estimated" (a physical corner), else none
    [validator]                   # the kinematic filter that validates and starts it
                                  # (VelocityEstimatorSettings, pneusus_hil.estimation.velocity)
    [static_pressure]             # the reference the controllers' pressure deviation is taken
                                  # from; the wire carries the gauge pressure (StaticPressure-
                                  # Settings, pneusus_hil.estimation.static_pressure)
    mode = "zero"                 # zero: the paper corner (its gauge pressure is P_as) |
                                  # estimated: a physical corner, from its force balance with
                                  # the corner data below (defaults: the physical corner's)
    bellow_area_m2 = 0.0047       # and spring_force_at_ride_height_n, suspension_stiffness_n_m,
                                  # suspension_damping_n_s_m, compression_stop_gap_m,
                                  # rebound_stop_gap_m, bump_stop_stiffness_n_m,
                                  # bump_stop_cubic_stiffness_n_m3, gravity_m_s2,
                                  # time_constant_s = 0.05 (each of three lag stages)
    fast_time_constant_s = 0.03   # a faster balance beside it for a changing load (0: none),
    fast_dead_band_pa = 10000.0   # followed where it departs by more than this
    [stuck_readings]              # a reading that keeps one value while it must move is a
                                  # stuck sensor: inputs invalid (SAFE) until it changes
                                  # (StuckReadingSettings, pneusus_hil.daemon.stuck_readings)
    bellow_pressure_time_s = 0.05 # 0..60 s of one value with the valve held at valve_motion_v;
                                  # 0 = not judged
    body_height_time_s = 0.0      # 0..60 s of one value while the wheel moved
                                  # height_motion_m: 0.1 where the heights carry noise (a
                                  # noise-free, well controlled body can keep still)
    wheel_height_time_s = 0.0     # 0..60 s while the body moved (off: no proof under active
                                  # control)
    height_motion_m = 0.003       # 1e-5..1 m
    valve_motion_v = 1.0          # 0.01..10 V
    [telemetry]
    sink = "off"                  # off | file | url | spawn
    path = ""                     # sink = "file": the .rrd file to write
    url = ""                      # sink = "url": rerun+http://HOST:PORT/proxy
    memory_limit = "1GB"          # sink = "spawn": memory limit of the spawned viewer
    [controller]                  # the controllers' settings, the schema of a scenario file's
                                  # [controller] table (ControllerParameters, pneusus_hil.control.
                                  # parameters): gains, [controller.performance], .reference,
                                  # .funnel, .proposed_road, .skyhook, .lqr; every controller the
                                  # daemon builds (the selected and the switchable ones) uses it
    [log]
    candump = ""                  # a .log file (candump format) of every frame; "" = none
    [emulator]                    # reserved for pneusus-emulator, not read by the daemon

Relative paths are resolved against the directory of the configuration file, so a file in
``/etc/pneusus-hil`` can say ``dbc = "pneusus.dbc"``. Every error is a
:class:`~pneusus_hil.errors.ConfigError` naming the file, the field (``table.key``), the value
and what is allowed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pneusus_hil import config as helpers
from pneusus_hil.can.frames import SensorAuthenticationFrame, SensorFrame, SupervisorRequest
from pneusus_hil.can.transport import TransportConfig
from pneusus_hil.control.parameters import ControllerParameters, NominalModel
from pneusus_hil.control.registry import CONTROLLER_NAMES
from pneusus_hil.daemon.core_settings import MAXIMUM_BRIDGE_PERIODS
from pneusus_hil.daemon.safety_gate import SafetyGateSettings
from pneusus_hil.daemon.state_machine import StateMachineSettings
from pneusus_hil.daemon.stuck_readings import StuckReadingSettings
from pneusus_hil.errors import ConfigError
from pneusus_hil.estimation.bump_stops import BUMP_STOP_FIELDS
from pneusus_hil.estimation.model_design import ISO_8608_CLASS_PSD_M3, ModelBasedEstimatorSettings
from pneusus_hil.estimation.static_pressure import StaticPressureSettings
from pneusus_hil.estimation.velocity import VelocityEstimatorSettings
from pneusus_hil.telemetry.sink import SinkSettings

CONTROL_RATES_HZ: tuple[int, ...] = (200, 500, 1000)
TABLES: tuple[str, ...] = (
    "bus", "daemon", "safety", "security", "estimator", "validator", "static_pressure",
    "stuck_readings", "controller", "telemetry", "log", "emulator",
)
MAXIMUM_VOLTAGE_LIMIT_V = 10.0
MAXIMUM_RATE_LIMIT_V_S = 1e6
DAEMON_RECEIVES: tuple[type, ...] = (SensorFrame, SensorAuthenticationFrame, SupervisorRequest)
"""The frames the daemon consumes: its bus receives only these (``[bus] receive_filter``)."""


@dataclass(frozen=True)
class DaemonSettings:
    """The control loop.

    Attributes:
        dbc_path: the CAN matrix; ``None`` is the DBC shipped with pneusus-hil.
        rate_hz: control rate in Hz (200, 500 or 1000).
        controller: controller name (see :data:`pneusus_hil.control.registry.CONTROLLER_NAMES`).
        auto_engage: engage without a supervisor enable request.
        valid_periods_to_recover: consecutive good periods to leave INIT or SAFE.
        sensor_timeout_periods: control periods after which a sensor frame is stale (1.5..3).
        bridge_limit_periods: longest gap (periods, 0..6) bridged on the model-based
            prediction while the road model says it is safe; 0: none beyond the hold.
        bridge_road_class: the roughest ISO 8608 class the bridge is allowed on.
    """

    dbc_path: Path | None = None
    rate_hz: int = 500
    controller: str = "proposed"
    auto_engage: bool = False
    valid_periods_to_recover: int = 10
    sensor_timeout_periods: float = 3.0
    bridge_limit_periods: int = 0
    bridge_road_class: str = "B"

    @property
    def period_s(self) -> float:
        """Control period in s."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class SecuritySettings:
    """Authentication of supervisor requests (``None`` key path: every request is rejected).

    Attributes:
        key_path: the AES-128 key file (see :mod:`pneusus_hil.daemon.authentication`).
        freshness_path: where the latest accepted freshness value is kept across restarts.
        verify_attempts: freshness candidates tried per request (1..256).
        authenticate_sensor_frames: accept sensor frames only with a valid
            SensorAuthentication frame (:mod:`pneusus_hil.can.secoc`, frame streams).
        authenticate_valve_commands: follow every valve command with its
            CommandAuthentication frame.
        frame_freshness_path: where the sensor stream's freshness lease is kept.
    """

    key_path: Path | None = None
    freshness_path: Path | None = None
    verify_attempts: int = 4
    authenticate_sensor_frames: bool = False
    authenticate_valve_commands: bool = False
    frame_freshness_path: Path | None = None


@dataclass(frozen=True)
class LogSettings:
    """Recording of the bus traffic (``None``: no recording)."""

    candump_path: Path | None = None


@dataclass(frozen=True)
class DaemonConfig:
    """Everything ``pneusus-hil run`` needs; ``source`` is the file it came from."""

    bus: TransportConfig = field(
        default_factory=lambda: TransportConfig(receive_frames=DAEMON_RECEIVES))
    """The daemon's bus: by default it receives only :data:`DAEMON_RECEIVES`."""
    daemon: DaemonSettings = field(default_factory=DaemonSettings)
    safety: SafetyGateSettings = field(default_factory=SafetyGateSettings)
    security: SecuritySettings = field(default_factory=SecuritySettings)
    estimator: ModelBasedEstimatorSettings = field(
        default_factory=lambda: ModelBasedEstimatorSettings.from_nominal(NominalModel()))
    validator: VelocityEstimatorSettings = field(default_factory=VelocityEstimatorSettings)
    static_pressure: StaticPressureSettings = field(default_factory=StaticPressureSettings)
    stuck_readings: StuckReadingSettings = field(default_factory=StuckReadingSettings)
    controller: ControllerParameters = field(default_factory=ControllerParameters)
    """Every controller's settings (``[controller]``, as in a scenario file)."""
    telemetry: SinkSettings = field(default_factory=SinkSettings)
    log: LogSettings = field(default_factory=LogSettings)
    source: str | None = None

    @property
    def state_machine(self) -> StateMachineSettings:
        """The state machine's settings."""
        return StateMachineSettings(
            auto_engage=self.daemon.auto_engage,
            valid_periods_to_recover=self.daemon.valid_periods_to_recover,
        )

    def check_paths(self) -> None:
        """Raise a ConfigError if a file the daemon must read does not exist (the DBC)."""
        dbc = self.daemon.dbc_path
        if dbc is not None and not dbc.is_file():
            raise ConfigError("daemon.dbc", str(dbc), "no such file", self.source)


def load_daemon_config(path: str | Path) -> DaemonConfig:
    """Read and validate the daemon configuration file ``path``."""
    file_path = Path(path)
    values = helpers.load_toml(file_path)
    return daemon_config_from_mapping(
        values, source=str(file_path), base=file_path.absolute().parent
    )


def daemon_config_from_mapping(
    values: Mapping[str, Any], source: str | None = None, base: Path | None = None
) -> DaemonConfig:
    """Validate already parsed TOML ``values``; relative paths are taken relative to ``base``."""
    helpers.reject_unknown_keys(values, TABLES, "", source)
    tables = {name: helpers.table(values.get(name, {}), name, source) for name in TABLES}
    directory = base if base is not None else Path.cwd()
    daemon = _daemon(tables["daemon"], source, directory)
    estimator = ModelBasedEstimatorSettings.from_table(
        dict(tables["estimator"]), NominalModel(), "estimator.", source
    )
    validator = VelocityEstimatorSettings.from_table(
        dict(tables["validator"]), "validator.", source
    )
    static_pressure = StaticPressureSettings.from_table(
        tables["static_pressure"], "static_pressure.", source)
    if not any(name in tables["estimator"] for name in BUMP_STOP_FIELDS):
        estimator = replace(estimator, **static_pressure.bump_stops())
    return DaemonConfig(
        bus=TransportConfig.from_table(tables["bus"], "bus.", source,
                                       receive_frames=DAEMON_RECEIVES, dbc_path=daemon.dbc_path),
        daemon=daemon,
        safety=_safety(tables["safety"], source),
        security=_security(tables["security"], source, directory),
        estimator=estimator,
        validator=validator,
        static_pressure=static_pressure,
        stuck_readings=StuckReadingSettings.from_table(
            dict(tables["stuck_readings"]), "stuck_readings.", source),
        controller=ControllerParameters.from_table(dict(tables["controller"]), "controller.",
                                                   source),
        telemetry=SinkSettings.from_table(tables["telemetry"], "telemetry.", source, directory),
        log=_log(tables["log"], source, directory),
        source=source,
    )


def _daemon(values: Mapping[str, Any], source: str | None, directory: Path) -> DaemonSettings:
    known = ("dbc", "rate_hz", "controller", "auto_engage", "valid_periods_to_recover",
             "sensor_timeout_periods", "bridge_limit_periods", "bridge_road_class")
    helpers.reject_unknown_keys(values, known, "daemon.", source)
    defaults = DaemonSettings()
    rate = values.get("rate_hz", defaults.rate_hz)
    if isinstance(rate, bool) or rate not in CONTROL_RATES_HZ:
        allowed = ", ".join(str(value) for value in CONTROL_RATES_HZ)
        raise ConfigError("daemon.rate_hz", rate, f"allowed: {allowed} (Hz)", source)
    return DaemonSettings(
        dbc_path=helpers.path_field(values, "dbc", "daemon.", source, directory),
        rate_hz=int(rate),
        controller=helpers.choice(values.get("controller", defaults.controller),
                                  "daemon.controller", CONTROLLER_NAMES, source),
        auto_engage=helpers.boolean(values.get("auto_engage", defaults.auto_engage),
                                    "daemon.auto_engage", source),
        valid_periods_to_recover=helpers.integer(
            values.get("valid_periods_to_recover", defaults.valid_periods_to_recover),
            "daemon.valid_periods_to_recover", low=1, high=100_000, source=source),
        sensor_timeout_periods=helpers.number(
            values.get("sensor_timeout_periods", defaults.sensor_timeout_periods),
            "daemon.sensor_timeout_periods", low=1.5, high=3.0, source=source),
        bridge_limit_periods=helpers.integer(
            values.get("bridge_limit_periods", defaults.bridge_limit_periods),
            "daemon.bridge_limit_periods", low=0, high=MAXIMUM_BRIDGE_PERIODS, source=source),
        bridge_road_class=helpers.choice(
            values.get("bridge_road_class", defaults.bridge_road_class),
            "daemon.bridge_road_class", tuple(ISO_8608_CLASS_PSD_M3), source),
    )


def _safety(values: Mapping[str, Any], source: str | None) -> SafetyGateSettings:
    helpers.reject_unknown_keys(values, ("voltage_limit_v", "rate_limit_v_s"), "safety.", source)
    defaults = SafetyGateSettings()
    return SafetyGateSettings(
        voltage_limit_v=helpers.number(
            values.get("voltage_limit_v", defaults.voltage_limit_v), "safety.voltage_limit_v",
            low=0.0, high=MAXIMUM_VOLTAGE_LIMIT_V, low_inclusive=False, source=source),
        rate_limit_v_s=helpers.number(
            values.get("rate_limit_v_s", defaults.rate_limit_v_s), "safety.rate_limit_v_s",
            low=0.0, high=MAXIMUM_RATE_LIMIT_V_S, low_inclusive=False, source=source),
    )


def _security(values: Mapping[str, Any], source: str | None, directory: Path) -> SecuritySettings:
    helpers.reject_unknown_keys(values, ("key_path", "freshness_path", "verify_attempts",
                                         "authenticate_sensor_frames",
                                         "authenticate_valve_commands", "frame_freshness_path"),
                                "security.", source)
    key_path = helpers.path_field(values, "key_path", "security.", source, directory)
    freshness_path = helpers.path_field(values, "freshness_path", "security.", source, directory)
    if key_path is not None and freshness_path is None:
        raise ConfigError("security.freshness_path", values.get("freshness_path", ""),
                          "required with security.key_path (freshness survives a restart)",
                          source)
    if key_path is not None and freshness_path == key_path:
        raise ConfigError("security.freshness_path", str(freshness_path),
                          "must differ from security.key_path", source)
    attempts = helpers.integer(values.get("verify_attempts", 4), "security.verify_attempts",
                               low=1, high=256, source=source)
    sensor, commands = (
        helpers.boolean(values.get(name, False), f"security.{name}", source)
        for name in ("authenticate_sensor_frames", "authenticate_valve_commands")
    )
    frame_path = helpers.path_field(values, "frame_freshness_path", "security.", source,
                                    directory)
    for name, enabled in (("authenticate_sensor_frames", sensor),
                          ("authenticate_valve_commands", commands)):
        if enabled and key_path is None:
            raise ConfigError(f"security.{name}", True,
                              "needs security.key_path (the key shared with the corner)", source)
    if sensor and frame_path is None:
        raise ConfigError("security.frame_freshness_path", values.get("frame_freshness_path", ""),
                          "required with security.authenticate_sensor_frames (the sensor "
                          "freshness survives a restart)", source)
    if frame_path is not None and frame_path in (key_path, freshness_path):
        raise ConfigError("security.frame_freshness_path", str(frame_path),
                          "must differ from security.key_path and security.freshness_path",
                          source)
    return SecuritySettings(key_path=key_path, freshness_path=freshness_path,
                            verify_attempts=attempts, authenticate_sensor_frames=sensor,
                            authenticate_valve_commands=commands,
                            frame_freshness_path=frame_path)


def _log(values: Mapping[str, Any], source: str | None, directory: Path) -> LogSettings:
    helpers.reject_unknown_keys(values, ("candump",), "log.", source)
    path = helpers.path_field(values, "candump", "log.", source, directory)
    if path is not None and path.suffix != ".log":
        raise ConfigError("log.candump", str(path), "a candump file ending in .log", source)
    return LogSettings(candump_path=path)
