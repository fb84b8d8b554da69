"""A bad scenario file is one ConfigError that names the file, the field, the value and the
allowed range: the check the controller-settings tests share."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneusus_hil.errors import ConfigError
from pneusus_hil.sim.scenario import load_scenario


def assert_bad_scenario_names(tmp_path: Path, content: str, expected: str) -> None:
    """Write ``content`` as a scenario file; loading it must raise a ConfigError whose message
    starts with the file's path and contains ``expected``."""
    path = tmp_path / "bad.toml"
    path.write_text(content)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"{path}: ")
    assert expected in str(error.value)
