"""Every controller's bumpless start: ``reset(initial_measurement, initial_command_v,
command_rate_limit_v_s)`` continues the command from the applied voltage and is ``reset()``
before the first step (issue 12, item 3)."""

from __future__ import annotations

import math

import pytest

from pneusus_hil.control.base import Controller, Measurement
from pneusus_hil.control.parameters import ControllerParameters
from pneusus_hil.control.registry import CONTROLLER_NAMES, make_controller

RATE_HZ = 500.0
PERIOD_S = 1.0 / RATE_HZ
RATE_LIMIT_V_S = 5000.0
STEP_V = RATE_LIMIT_V_S * PERIOD_S  # 10 V per period at 500 Hz
#: The paper-literal variant diverges by design (its module docstring); it is not run warm.
NAMES = tuple(name for name in CONTROLLER_NAMES if name != "proposed_paper_literal")


def _measurement(t_s: float) -> Measurement:
    """A body moving at 1.5 Hz (amplitude 12 mm) over a wheel at 4 Hz (3 mm), SI."""
    w_body, w_wheel = 2.0 * math.pi * 1.5, 2.0 * math.pi * 4.0
    return Measurement(
        body_height_m=0.012 * math.sin(w_body * t_s),
        body_velocity_m_s=0.012 * w_body * math.cos(w_body * t_s),
        wheel_height_m=0.003 * math.sin(w_wheel * t_s),
        wheel_velocity_m_s=0.003 * w_wheel * math.cos(w_wheel * t_s),
        bellow_pressure_pa=1.5e4 * math.sin(w_body * t_s + 0.4),
    )


def _run(controller: Controller, start_s: float, periods: int) -> list[float]:
    """Step ``controller`` on the moving plant from plant time ``start_s``; its commands in V."""
    return [controller.step(k * PERIOD_S, _measurement(start_s + k * PERIOD_S)).valve_voltage_v
            for k in range(periods)]


@pytest.mark.parametrize("name", NAMES)
def test_a_warm_start_before_the_first_step_is_a_plain_reset(name: str) -> None:
    """At rest with 0 V applied, a first engagement reproduces the offline run exactly."""
    plain = make_controller(name, ControllerParameters(), RATE_HZ)
    plain.reset()
    warm = make_controller(name, ControllerParameters(), RATE_HZ)
    warm.reset(_measurement(0.0), 0.0, RATE_LIMIT_V_S)
    assert _run(warm, 0.0, 300) == _run(plain, 0.0, 300)


@pytest.mark.parametrize("name", NAMES)
def test_a_plain_reset_after_running_forgets_everything(name: str) -> None:
    fresh = make_controller(name, ControllerParameters(), RATE_HZ)
    fresh.reset()
    used = make_controller(name, ControllerParameters(), RATE_HZ)
    used.reset()
    _run(used, 0.0, 400)
    used.reset()
    assert _run(used, 0.0, 300) == _run(fresh, 0.0, 300)


@pytest.mark.parametrize("initial_command_v", [-10.0, -3.0, 0.0, 6.5, 10.0])
@pytest.mark.parametrize("name", NAMES)
def test_the_command_continues_from_the_applied_voltage_within_the_rate_limit(
        name: str, initial_command_v: float) -> None:
    """After 0.8 s on a moving plant the controller is restarted warm with ``initial_command_v``
    applied: while its command transfer lasts (``transfer.active`` before the step), no command
    steps by more than the gate's step from the one before, the first from the applied voltage;
    every command is finite. After the transfer the law's own switching (saturated, +-10 V) may
    ask for more, which the gate limits: that is not the start's doing."""
    controller = make_controller(name, ControllerParameters(), RATE_HZ)
    controller.reset()
    _run(controller, 0.0, 400)
    controller.reset(_measurement(0.8), initial_command_v, RATE_LIMIT_V_S)
    previous_v = initial_command_v
    transferring = [controller.transfer.active]  # type: ignore[attr-defined]
    for k in range(150):
        during = controller.transfer.active  # type: ignore[attr-defined]
        command_v = controller.step(k * PERIOD_S, _measurement(0.8 + k * PERIOD_S)).valve_voltage_v
        assert math.isfinite(command_v)
        if during:
            assert abs(command_v - previous_v) <= STEP_V + 1e-12, k
        transferring.append(during)
        previous_v = command_v
    assert transferring[0]  # the start always transfers
    assert not controller.transfer.active  # type: ignore[attr-defined]  # and it ends


def test_an_invalid_initial_command_is_refused() -> None:
    controller = make_controller("proposed", ControllerParameters(), RATE_HZ)
    for bad_v, bad_rate in ((math.nan, RATE_LIMIT_V_S), (0.0, 0.0), (math.inf, RATE_LIMIT_V_S)):
        with pytest.raises(ValueError, match="bumpless start"):
            controller.reset(_measurement(0.0), bad_v, bad_rate)
