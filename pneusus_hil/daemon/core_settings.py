"""The control core's settings and counters (:class:`~pneusus_hil.daemon.core.DaemonCore`).

:class:`CoreSettings` is everything the core needs besides the codec, checked when it is made
(the bridge limit, the bridging road class, the switchable controllers); :class:`CoreCounters`
are the counts the daemon reports (status frame, telemetry, logs), with :func:`safe_cause`
naming the entries into SAFE. Both are re-exported by :mod:`pneusus_hil.daemon.core`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pneusus_hil.can.frames import FaultFlag
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import CONTROLLER_NAMES
from pneusus_hil.daemon.safety_gate import SafetyGateSettings
from pneusus_hil.daemon.state_machine import StateMachineSettings
from pneusus_hil.daemon.stuck_readings import StuckReadingSettings
from pneusus_hil.estimation.model_design import (
    ISO_8608_CLASS_PSD_M3,
    ModelBasedEstimatorSettings,
)
from pneusus_hil.estimation.static_pressure import StaticPressureSettings
from pneusus_hil.estimation.velocity import VelocityEstimatorSettings

MAXIMUM_BRIDGE_PERIODS = 6
"""The longest gap the model-based prediction may bridge (the 7th frame's counter step)."""


@dataclass(frozen=True)
class CoreSettings:
    """Everything the control core needs besides the codec (SI units)."""

    controller: str = "proposed"
    rate_hz: float = 500.0
    controller_parameters: ControllerParameters = field(default_factory=ControllerParameters)
    state_machine: StateMachineSettings = field(
        default_factory=lambda: StateMachineSettings(auto_engage=True)
    )
    safety: SafetyGateSettings = field(default_factory=SafetyGateSettings)
    estimator: ModelBasedEstimatorSettings | None = None
    """The model-based filter's model and tuning (``None``: the controllers' nominal model)."""
    validator: VelocityEstimatorSettings | None = None
    """The kinematic filter that validates the heights and starts the model-based one."""
    static_pressure: StaticPressureSettings = field(default_factory=StaticPressureSettings)
    """The static-pressure reference the controllers' pressure deviation is taken from (the
    wire carries the gauge pressure; ``zero``, the default, passes it on: the paper corner)."""
    sensor_timeout_periods: float = 3.0
    status_period_s: float = 0.02
    hold_missing_periods: int = 2
    """Degraded operation: periods (0..2) run on the held estimate when a sensor frame is
    missing while ACTIVE; the receive monitor then accepts a counter gap of this many lost
    frames. 0: no hold (the emulator holds the last command, gaps of one frame accepted)."""
    bridge_limit_periods: int = 0
    """Degraded operation beyond the hold: while ACTIVE and the road model says it is safe
    (the estimator runs at a road no rougher than ``bridge_road_class``), up to this many
    missing sensor frames in a row (the hold's included) are bridged on the model-based
    prediction. The receive monitor's timeout then becomes ``bridge_limit_periods + 1``
    periods, the hard stop; ``sensor_timeout_periods`` still applies whenever the road model
    does not say it is safe. 0 (or not above ``hold_missing_periods``): no bridging beyond
    the hold. Allowed: 0..6 (the E2E counter accepts a gap of at most 7)."""
    bridge_road_class: str = "B"
    """The roughest ISO 8608 road (A..E, at the estimator's ``speed_m_s``) on which the
    model-based prediction may bridge a gap beyond the hold."""
    funnel_loss_periods: int = 5
    """Supervision of the PPF-based controllers (ppf, proposed): after this many consecutive
    periods with the measured e1 on or outside the controller's funnel (its ``funnel_touches``
    count grows) the output counts as invalid, so the daemon goes SAFE and re-engages with a
    funnel around the present error. 0 disables it."""
    switchable_controllers: tuple[str, ...] | None = None
    """Controllers an authenticated supervisor request may select at run time (``None``: every
    registered controller). Each is built when the core starts (the LQR design, the
    reference tables), so a switch costs a reset in the loop, not a design; a request naming
    another is refused and counted."""
    stuck_readings: StuckReadingSettings = field(default_factory=StuckReadingSettings)
    """When a sensor reading that keeps one value while the corner moves counts as stuck
    (:mod:`pneusus_hil.daemon.stuck_readings`): the period's inputs are then invalid."""
    bumpless_engagement: bool = True
    """Engagements and switches start the controller from the measured state and the last
    applied voltage (:mod:`pneusus_hil.control.base`) and restart the estimator only when it
    is suspect. ``False``: the engagement of earlier versions (plain ``reset()``, the
    estimator restarted at every engagement), kept so the difference can be measured
    (``benchmarks/fault_table.py --no-bumpless``)."""

    def __post_init__(self) -> None:
        if (isinstance(self.bridge_limit_periods, bool)
                or not isinstance(self.bridge_limit_periods, int)
                or not 0 <= self.bridge_limit_periods <= MAXIMUM_BRIDGE_PERIODS):
            raise ValueError(f"bridge_limit_periods = {self.bridge_limit_periods!r}: allowed "
                             f"0..{MAXIMUM_BRIDGE_PERIODS} (the E2E counter accepts a gap "
                             "of at most 7 frames)")
        if self.bridge_road_class not in ISO_8608_CLASS_PSD_M3:
            raise ValueError(f"bridge_road_class = {self.bridge_road_class!r}: allowed "
                             f"{', '.join(ISO_8608_CLASS_PSD_M3)}")
        if self.switchable_controllers is not None:
            unknown = [name for name in self.switchable_controllers
                       if name not in CONTROLLER_NAMES]
            if unknown:
                raise ValueError(f"unknown switchable controllers {unknown}; known: "
                                 f"{', '.join(CONTROLLER_NAMES)}")


@dataclass(frozen=True)
class EstimationCounts:
    """What the daemon's estimation rejected or restarted over a run (the run's totals, across
    the restarts after a failed period, which reset the estimator's own counters)."""

    rejected_body_samples: int = 0
    """Body-height samples the validator rejected (out of range, not finite, implausible)."""
    rejected_wheel_samples: int = 0
    """The same for the wheel height."""
    implausible_restarts: int = 0
    """Times the model restarted because its estimate left what a corner can do."""
    numeric_restarts: int = 0
    """Times the model restarted because a period's arithmetic failed inside it."""

    def __add__(self, other: EstimationCounts) -> EstimationCounts:
        return EstimationCounts(
            self.rejected_body_samples + other.rejected_body_samples,
            self.rejected_wheel_samples + other.rejected_wheel_samples,
            self.implausible_restarts + other.implausible_restarts,
            self.numeric_restarts + other.numeric_restarts,
        )

    def any(self) -> bool:
        """Whether anything was rejected or restarted."""
        return any((self.rejected_body_samples, self.rejected_wheel_samples,
                    self.implausible_restarts, self.numeric_restarts))


@dataclass
class CoreCounters:
    """Counts the daemon reports (status frame, telemetry, logs)."""

    control_steps: int = 0
    watchdog_periods: int = 0
    engagements: int = 0
    safe_episodes: dict[str, int] = field(default_factory=dict)
    """Entries into SAFE while running, by cause (see :func:`safe_cause`)."""
    non_finite_outputs: int = 0
    overruns: int = 0
    held_periods: int = 0
    """Periods run on the held estimate because the sensor frame was missing."""
    bridged_periods: int = 0
    """Those of them beyond ``hold_missing_periods``: bridged because the road model said
    it was safe (``bridge_limit_periods``)."""
    funnel_losses: int = 0
    """Times the funnel supervision declared the controller output invalid."""
    computation_failures: int = 0
    """Control periods whose arithmetic failed (an overflow, a value out of a function's
    domain) in the estimation or a controller: each ended in SAFE at 0 V."""
    range_periods: int = 0
    """Periods with a sensor reading at the limit of its DBC range (a saturated sensor)."""
    height_range_periods: int = 0
    stuck_reading_periods: int = 0
    """Periods with a sensor reading stuck while the corner moves (the inputs are invalid)."""
    """Those of them with a height reading at its limit (the period's inputs are invalid)."""
    range_guarded_periods: int = 0
    """Periods whose command was set to 0 V because it would have driven a saturated pressure
    reading further beyond its range (:meth:`DaemonCore.guard_pressure_range`)."""
    requests_accepted: int = 0
    requests_forged: int = 0
    """Requests whose MAC matched no acceptable freshness value."""
    requests_stale: int = 0
    """Authentic requests that were not fresh (replayed or delayed)."""
    requests_unauthenticated: int = 0
    """Requests received while no key is configured (all rejected)."""
    requests_unpersisted: int = 0
    """Authentic, fresh requests refused because their freshness value could not be stored."""
    requests_unknown_controller: int = 0
    """Authentic, fresh requests refused because they named a controller code the DBC does not
    define or one not in ``switchable_controllers`` (nothing changed)."""
    controller_switches: int = 0
    """Controllers switched at a period boundary on an accepted request."""


#: The SAFE cause counted when a height reading at its range limit made the inputs invalid.
SATURATED_HEIGHT_CAUSE = "height readings at their range limit"
#: The SAFE cause counted when a control period's arithmetic failed (DaemonCore: the period
#: ends in SAFE at 0 V and the estimation restarts; the process keeps running).
COMPUTATION_FAILURE_CAUSE = "a control period's computation failed"
STUCK_READING_CAUSE = "a sensor reading stuck while the corner moves"


def safe_cause(reason: FaultFlag) -> str:
    """A few words for why the daemon went SAFE (the most specific of the fault bits)."""
    if reason & FaultFlag.SENSOR_TIMEOUT:
        return "sensor frames late or missing"
    if reason & FaultFlag.SENSOR_INVALID:
        return "sensor frames invalid"
    if reason & FaultFlag.NON_FINITE:
        return "controller output invalid or funnel lost"
    return "other"
