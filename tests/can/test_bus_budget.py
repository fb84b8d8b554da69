"""Bus budget: frame bits with stuffing, load of the default configuration, dbc-report."""

from __future__ import annotations

import argparse

import pytest

from pneusus_hil.can.bus_budget import budget, format_report, frame_bits
from pneusus_hil.can.codec import Codec
from pneusus_hil.can.frames import SensorFrame, ValveCommandFrame
from pneusus_hil.cli import dbc_report


@pytest.mark.parametrize(("length", "extended", "nominal", "worst"), [
    (8, False, 111, 135),
    (8, True, 131, 160),
    (0, False, 47, 55),
])
def test_frame_bits_match_the_published_numbers(length: int, extended: bool, nominal: int,
                                                worst: int) -> None:
    assert frame_bits(length, extended_id=extended, worst_case=False) == nominal
    assert frame_bits(length, extended_id=extended) == worst


def test_default_configuration_is_at_most_half_of_500_kbit_s(codec: Codec) -> None:
    result = budget(codec.specs, 500.0)
    assert result.load(500_000) <= 0.5
    # 2 control frames at 500 Hz + status/adaptation at 50 Hz + request and the two
    # diagnostics frames at 10 Hz + the two wire-layout frames at 1 Hz.
    assert result.total_bits_per_s == 135 * (2 * 500 + 2 * 50 + 3 * 10 + 2 * 1)
    assert result.load(500_000) == pytest.approx(0.30564)


def test_highest_control_rates_under_half_load(codec: Codec) -> None:
    result = budget(codec.specs, 500.0)
    assert result.max_control_rate_hz(500_000) == 859
    assert result.max_control_rate_hz(1_000_000) == 1785
    assert budget(codec.specs, 859.0).load(500_000) <= 0.5
    assert budget(codec.specs, 860.0).load(500_000) > 0.5
    assert budget(codec.specs, 1000.0).load(500_000) > 0.5  # 1 kHz needs 1 Mbit/s
    assert budget(codec.specs, 1000.0).load(1_000_000) <= 0.5


def test_report_lists_every_frame_and_the_totals(codec: Codec) -> None:
    text = format_report(codec.specs, 500.0)
    for spec in codec.specs:
        assert spec.name in text
    assert "load at 500 kbit/s: 30.56 % (within the 50 % budget)" in text
    assert "highest control rate under 50 % load at 500 kbit/s: 859 Hz" in text
    assert "highest control rate under 50 % load at 1 Mbit/s: 1785 Hz" in text
    assert "1000 Hz: 57.56 % at 500 kbit/s (over budget)" in text


def test_authentication_frames_count_only_for_the_authenticated_streams(codec: Codec) -> None:
    default = budget(codec.specs, 500.0)
    assert "SensorAuthentication" not in {frame.name for frame in default.frames}
    sensor = budget(codec.specs, 500.0, [SensorFrame])
    both = budget(codec.specs, 500.0, [SensorFrame, ValveCommandFrame])
    assert sensor.total_bits_per_s == default.total_bits_per_s + 135 * 500
    assert both.total_bits_per_s == default.total_bits_per_s + 2 * 135 * 500
    assert sensor.load(500_000) == pytest.approx(0.44064)  # fits the 50 % budget at 500 Hz
    assert both.load(500_000) == pytest.approx(0.57564) and both.load(500_000) > 0.5
    assert both.load(1_000_000) == pytest.approx(0.28782)
    assert both.max_control_rate_hz(500_000) == 429
    assert both.max_control_rate_hz(1_000_000) == 892


def test_report_lists_the_authentication_frames_and_the_load_with_and_without(
    codec: Codec,
) -> None:
    text = format_report(codec.specs, 500.0)
    assert "SensorAuthentication    0x101     8  MAC" in text
    assert "CommandAuthentication   0x111     8  MAC" in text
    assert "load at 500 kbit/s: 30.56 % (within the 50 % budget)" in text  # without
    assert ("+ SensorAuthentication: 220320 bit/s, 44.06 % at 500 kbit/s, 22.03 % at 1 Mbit/s"
            in text)
    assert ("+ SensorAuthentication + CommandAuthentication: 287820 bit/s, 57.56 % at "
            "500 kbit/s (over budget), 28.78 % at 1 Mbit/s") in text
    assert "highest control rate under 50 % load: 429 Hz at 500 kbit/s, 892 Hz at 1 Mbit/s" in text


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pneusus-hil")
    dbc_report.register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_dbc_report_command_runs(capsys: pytest.CaptureFixture[str]) -> None:
    arguments = _parser().parse_args(["dbc-report"])
    assert arguments.func(arguments) == 0
    output = capsys.readouterr().out
    assert "CornerSensor" in output and "ReceiveDiagnostics" in output
    assert "AuthDiagnostics" in output
    assert "load at 500 kbit/s: 30.56 %" in output


def test_dbc_report_with_rate_and_dbc_options(dbc_path, capsys: pytest.CaptureFixture[str]) -> None:
    arguments = _parser().parse_args(["dbc-report", "--dbc", str(dbc_path), "--rate-hz", "1000"])
    assert arguments.func(arguments) == 0
    assert "load at 500 kbit/s: 57.56 % (OVER the 50 % budget)" in capsys.readouterr().out


def test_dbc_report_is_registered_in_the_command_line() -> None:
    from pneusus_hil import cli

    assert "dbc_report" in cli.SUBCOMMAND_MODULES


def test_dbc_report_rejects_a_bad_rate() -> None:
    arguments = _parser().parse_args(["dbc-report", "--rate-hz", "-5"])
    with pytest.raises(ValueError, match="--rate-hz"):
        arguments.func(arguments)
