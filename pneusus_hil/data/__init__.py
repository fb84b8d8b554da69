"""Files shipped inside the package: the DBC, the example scenarios and the deploy files.

In the repository these are links to the top-level ``dbc/``, ``scenarios/`` and ``deploy/``
(the single sources); a built wheel carries copies of them, so an installed pneusus-hil finds
them through :mod:`importlib.resources` wherever it runs, with no checkout.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: Example files a user can copy out of the package (``pneusus-hil examples``), by group.
EXAMPLE_GROUPS: dict[str, str] = {
    "scenarios": "scenarios",
    "deploy": "deploy",
}


def data_path(*parts: str) -> Path:
    """The installed path of a shipped file (``data_path("pneusus.dbc")``)."""
    return Path(str(resources.files(__name__).joinpath(*parts)))


def dbc_path() -> Path:
    """The DBC shipped with pneusus-hil."""
    return data_path("pneusus.dbc")
