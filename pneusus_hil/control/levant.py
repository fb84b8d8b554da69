"""Levant's robust exact differentiator as a command filter (paper eq. 23), discretised.

Continuous form, with e = L1 - a the error to the filter input a(t)::

    L1' = -R1 |e|^(1/2) sign(e) + L2
    L2' = -R2 sign(e)

L1 is the filtered command x_c and L1' its derivative x_c'. (The paper prints the second line
as sign(L2 - L1'); the standard differentiator of its reference [55], used here, has sign(e).)

Two discretisations are provided:

* ``implicit`` (default): a backward-Euler step in closed form (CONTROL_NOTES change 1). With
  w = L1 - a + dt L2: if |w| <= dt^2 R2 the new error is 0 and s = w / (dt^2 R2); otherwise
  s = sign(w) and sqrt|e+| = (-dt R1 + sqrt(dt^2 R1^2 + 4 (|w| - dt^2 R2))) / 2. Then
  L2+ = L2 - dt R2 s and the derivative output is L2+ - R1 sqrt|e+| s. The set-valued sign is
  resolved exactly, so the output does not chatter by R2 dt every step.
* ``explicit``: forward Euler, as a literal transcription would do; kept for the paper-literal
  controller variant, where it produces the chattering the paper's continuous analysis hides.

A filter starts on its first input (x_c = a, no lag). After :meth:`reset` it starts with zero
derivative; after :meth:`warm_reset` with the derivative it had when it last ran, in both the
output and the integral state L2, as a filter that had kept tracking an input moving at that
rate. The controllers' bumpless starts use :meth:`reset` (a derivative kept over an outage
belongs to a plant that has moved on; measured in ``benchmarks/bumpless.py``).
"""

from __future__ import annotations

import math


class LevantDifferentiator:
    """Second-order sliding-mode differentiator stepped at a fixed period.

    Args:
        r1: R1 gain in (input unit)^(1/2)/s.
        r2: R2 gain in (input unit)/s^2; bounds the derivative's rate of change.
        period_s: step period dt in s.
        implicit: backward-Euler closed-form step (True) or forward Euler (False).
    """

    def __init__(self, r1: float, r2: float, period_s: float, implicit: bool = True) -> None:
        if r1 <= 0.0 or r2 <= 0.0 or period_s <= 0.0:
            raise ValueError("the Levant gains R1, R2 and the period must be positive")
        self.r1 = r1
        self.r2 = r2
        self.period_s = period_s
        self.implicit = implicit
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next step starts on its input with zero derivative."""
        self.value = 0.0
        self.derivative = 0.0
        self._integral_state = 0.0
        self._initialised = False
        self._start_derivative = 0.0

    def warm_reset(self) -> None:
        """Bumpless start: the next step starts on its input, as after :meth:`reset`, but with
        the derivative the filter had (0 if it never ran or the derivative is not finite): the
        rate at which its input was moving when the controller last ran."""
        kept = self.derivative if self._initialised else 0.0
        self.reset()
        self._start_derivative = kept if math.isfinite(kept) else 0.0

    def step(self, command: float) -> tuple[float, float]:
        """Filter one new input sample; return (x_c, x_c') in the input's units and per s.

        The implicit step is written out here (it runs twice a period in every command-filtered
        controller); the explicit one is :meth:`_step_explicit`."""
        if not self._initialised:
            self.value = command
            self.derivative = self._start_derivative
            self._integral_state = self._start_derivative
            self._start_derivative = 0.0
            self._initialised = True
            return self.value, self.derivative
        if not self.implicit:
            self._step_explicit(command)
            return self.value, self.derivative
        dt = self.period_s
        w = self.value - command + dt * self._integral_state
        threshold = dt * dt * self.r2
        if abs(w) <= threshold:
            sign = w / threshold
            root = 0.0
        else:
            sign = 1.0 if w > 0.0 else -1.0
            b = dt * self.r1
            root = 0.5 * (-b + math.sqrt(b * b + 4.0 * (abs(w) - threshold)))
        integral = self._integral_state - dt * self.r2 * sign
        self._integral_state = integral
        derivative = self.derivative = integral - self.r1 * root * sign
        value = self.value = command + sign * root * root
        return value, derivative

    def _step_explicit(self, command: float) -> None:
        dt = self.period_s
        error = self.value - command
        sign = (error > 0.0) - (error < 0.0)
        self.derivative = -self.r1 * math.sqrt(abs(error)) * sign + self._integral_state
        self.value += dt * self.derivative
        self._integral_state -= dt * self.r2 * sign
