"""The plants the stepper can run, behind one interface, and the factory that picks one.

A scenario's ``[plant] model`` chooses the plant (:data:`plant_emulator.scenario.PLANT_MODELS`):

* ``paper``: :class:`plant_emulator.model.QuarterCar`, eqs. (1)-(11), five states, the
  controllers' own design model (deviations from the static equilibrium, no gravity), exact
  sensors. The default, and the reference for the paper's figures.
* ``physical``: :class:`plant_emulator.physical_corner.PhysicalCorner`, the physical
  air-spring corner (gravity, absolute pressure with the air mass as state, ISO 6358 valve with
  lag and dead band, tire that only pushes, bump stops; seven states) with its sensor model.

Both implement :class:`SteppedPlant`, which is all that :class:`plant_emulator.stepper.
PlantStepper`, the emulator core and the offline loop use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from plant_emulator.model import PlantOutputs, QuarterCar
from plant_emulator.physical_corner import PhysicalCorner
from plant_emulator.physical_parameters import PhysicalParameters
from plant_emulator.profiles import MassProfile
from plant_emulator.road import RoadProfile
from plant_emulator.scenario import PlantScenario


class SteppedPlant(Protocol):
    """What the stepper needs of a plant (SI units throughout).

    Attributes:
        model: the scenario's ``plant.model`` name.
        state_names: names of the integrated states, in order.
        runaway_limits: per state, the magnitude beyond which the run counts as diverged.
        extra_columns: recorded columns besides the common ones, in order.
        design_state_is_state: True when :meth:`design_state` returns the state itself (the
            paper plant), so a full-state measurement can skip the call.
        road, mass: the road and load profiles.
    """

    model: str
    state_names: tuple[str, ...]
    runaway_limits: tuple[float, ...]
    extra_columns: tuple[str, ...]
    design_state_is_state: bool
    road: RoadProfile
    mass: MassProfile

    def derivative(self, t_s: float, state: Sequence[float],
                   valve_voltage_v: float) -> tuple[float, ...]:
        """Time derivative of the state under a held valve command (V)."""
        ...

    def outputs(self, t_s: float, state: Sequence[float]) -> PlantOutputs:
        """Derived quantities (accelerations, RSD, RTF, ...)."""
        ...

    def initial_state(self, design_state: Sequence[float]) -> tuple[float, ...]:
        """The integrated state for a start given in design coordinates
        (z_s m, z_s' m/s, z_u m, z_u' m/s, P_as Pa)."""
        ...

    def design_state(
        self, t_s: float, state: Sequence[float]
    ) -> tuple[float, float, float, float, float]:
        """The controllers' design-model state (z_s, z_s', z_u, z_u', bellow pressure
        deviation from the static pressure of the true load) of ``state``."""
        ...

    def extra_values(self, t_s: float, state: Sequence[float]) -> tuple[float, ...]:
        """The values of :attr:`extra_columns`."""
        ...

    def sensor_values(self, t_s: float, state: Sequence[float]) -> tuple[float, float, float]:
        """True (body height m, wheel height m, bellow gauge pressure Pa)."""
        ...

    def sensor_reading(self, t_s: float, state: Sequence[float]) -> tuple[float, float, float]:
        """What the sensors read at ``t_s`` (the same reading for repeated calls at one
        time)."""
        ...


def make_plant(
    scenario: PlantScenario, sample_period_s: float | None = None
) -> QuarterCar | PhysicalCorner:
    """The plant of ``scenario`` (its parameters' type says which), with its sensors sampled
    every ``sample_period_s`` (s; the control period)."""
    if isinstance(scenario.plant, PhysicalParameters):
        return PhysicalCorner(scenario.plant, scenario.road, scenario.mass, scenario.sensors,
                              sample_period_s)
    return QuarterCar(scenario.plant, scenario.road, scenario.mass)
