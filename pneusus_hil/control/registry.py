"""Controllers by name: the one place that maps a user's choice to a controller object."""

from __future__ import annotations

from collections.abc import Callable

from pneusus_hil.control.backstepping import Backstepping, PpfBackstepping
from pneusus_hil.control.base import Controller
from pneusus_hil.control.cfc import CommandFilteredController
from pneusus_hil.control.lqr import LqrController
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.passive import PassiveController
from pneusus_hil.control.proposed import PAPER_LITERAL_VARIANT, ProposedController
from pneusus_hil.control.proposed_road import make_proposed_road
from pneusus_hil.control.skyhook import SkyhookController
from pneusus_hil.errors import ConfigError

_FACTORIES: dict[str, Callable[[ControllerParameters, float], Controller]] = {
    "passive": PassiveController,
    "backstepping": Backstepping,
    "cfc": CommandFilteredController,
    "ppf": PpfBackstepping,
    "proposed": ProposedController,
    "proposed_paper_literal": lambda p, dt: ProposedController(p, dt, PAPER_LITERAL_VARIANT),
    "skyhook": SkyhookController,
    "lqr": LqrController,
    "proposed_road": make_proposed_road,
}

#: Every selectable controller, in the order of the comparison tables.
CONTROLLER_NAMES: tuple[str, ...] = tuple(_FACTORIES)
#: The paper's comparison set (Section IV).
COMPARISON_CONTROLLERS: tuple[str, ...] = ("passive", "backstepping", "cfc", "ppf", "proposed")


def make_controller(name: str, parameters: ControllerParameters, rate_hz: float) -> Controller:
    """Build the controller ``name`` stepping at ``rate_hz``; unknown names are a ConfigError."""
    if name not in _FACTORIES:
        raise ConfigError("controller", name, f"allowed: {', '.join(CONTROLLER_NAMES)}")
    if not rate_hz > 0.0:
        raise ConfigError("rate_hz", rate_hz, "must be > 0")
    return _FACTORIES[name](parameters, 1.0 / rate_hz)
