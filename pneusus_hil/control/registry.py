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
#: One sentence per controller, for the command line's help (same keys as the factories).
CONTROLLER_DESCRIPTIONS: dict[str, str] = {
    "passive": "the valve stays closed (u = 0): the reference every comfort change is against",
    "backstepping": "traditional backstepping on the nominal model (a paper baseline)",
    "cfc": "command-filtered backstepping with compensating signals (a paper baseline)",
    "ppf": "backstepping with the prescribed performance funnel (a paper baseline)",
    "proposed": "the paper's adaptive neural command-filtered backstepping with PPF, Nussbaum "
    "gain and input saturation, in its working discrete-time form",
    "proposed_paper_literal": "the same transcribed literally from the paper (diverges at 7 ms; "
    "kept to show why the changes are needed)",
    "skyhook": "sky-hook damping through a desired bellow pressure (road-ready baseline)",
    "lqr": "discrete LQR on the linearised quarter car with the pressure state (road-ready)",
    "proposed_road": "the proposed controller made ready for real roads (re-planning funnel, "
    "road-following reference, shared PPF front end)",
}
#: The paper's comparison set (Section IV).
COMPARISON_CONTROLLERS: tuple[str, ...] = ("passive", "backstepping", "cfc", "ppf", "proposed")


def make_controller(name: str, parameters: ControllerParameters, rate_hz: float) -> Controller:
    """Build the controller ``name`` stepping at ``rate_hz``; unknown names are a ConfigError."""
    if name not in _FACTORIES:
        raise ConfigError("controller", name, f"allowed: {', '.join(CONTROLLER_NAMES)}")
    if not rate_hz > 0.0:
        raise ConfigError("rate_hz", rate_hz, "must be > 0")
    return _FACTORIES[name](parameters, 1.0 / rate_hz)
