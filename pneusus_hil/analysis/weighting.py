"""Frequency weightings of body acceleration: the paper's W(s) (eq. 91) and ISO 2631-1 Wk.

Both are continuous transfer functions (acceleration in, weighted acceleration out, both m/s^2)
held as cascades of second-order sections in s. ISO 2631-1 Wk (parameters from ISO 2631-1:1997
Table A.2, identical in ISO 8041) is the product of

* band-limiting high pass  s^2 / (s^2 + w1 s / Q1 + w1^2),        f1 = 0.4 Hz, Q1 = 1/sqrt(2)
* band-limiting low pass   w2^2 / (s^2 + w2 s / Q2 + w2^2),       f2 = 100 Hz, Q2 = 1/sqrt(2)
* a-v transition           (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2), f3 = f4 = 12.5 Hz, Q4 = 0.63
* upward step              (s^2 + w5 s/Q5 + w5^2) / (s^2 + w6 s/Q6 + w6^2), gain (f5/f6)^2
                           below f5 and 1 above f6; f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91

with gain K = 1 (w_i = 2 pi f_i). This reproduces the Wk factors of ISO 2631-1 Table 3 (0.482 at
1 Hz, 1.054 at 6.3 Hz, ...), which are evaluated at the nominal band frequencies. The paper's
W(s) is split into sections with ``scipy.signal.zpk2sos(..., analog=True)``.

Discretisation: the whole cascade is discretised at once with the first-order (triangle) hold,
``scipy.signal.cont2discrete(method="foh")``, i.e. the output is the exact response of the
continuous filter to the piecewise-linear interpolation of the samples, and run as second-order
sections with ``scipy.signal.sosfilt``. The signal is taken as zero one sample before its first
value (ramping to it) and the filter starts from rest, like an instrument switched on at the start
of the run; the result equals ``scipy.signal.lsim`` of the continuous cascade on that input. Unlike
the bilinear transform this does not warp frequencies and does not need the 100 Hz band limit to
lie below the Nyquist frequency: at 200 Hz sampling the 100 Hz low pass is still the continuous
one, acting on the interpolated input, so nothing is dropped. What remains is the attenuation of
linear interpolation, about (pi f / rate)^2 / 3 at frequency f: 0.53 % at 8 Hz and 2.1 % at 16 Hz
for 200 Hz sampling, 0.02 % and 0.08 % for 1000 Hz. RMS values therefore agree within 1 % between
1000, 500 and 200 Hz up to about 10 Hz, the comfort band.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal

Section = tuple[tuple[float, float, float], tuple[float, float, float]]
"""One continuous second-order section (numerator, denominator), descending powers of s."""


@dataclass(frozen=True)
class ContinuousWeighting:
    """A continuous weighting filter as a cascade of second-order sections in s.

    Attributes:
        name: short identifier ("iso_wk", "paper_w").
        description: one line for tables and legends.
        sections: (numerator, denominator) coefficient triples in descending powers of s.
    """

    name: str
    description: str
    sections: tuple[Section, ...]

    def response(self, frequency_hz: np.ndarray | float) -> np.ndarray:
        """Complex frequency response W(j 2 pi f) at ``frequency_hz`` (dimensionless)."""
        omega = 2.0 * math.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        total = np.ones(omega.shape, dtype=complex)
        for numerator, denominator in self.sections:
            _, h = signal.freqs(numerator, denominator, worN=omega)
            total *= h
        return total

    def transfer_function(self) -> signal.TransferFunction:
        """The whole cascade as one continuous ``scipy.signal.TransferFunction``."""
        numerator = np.array([1.0])
        denominator = np.array([1.0])
        for num, den in self.sections:
            numerator = np.polymul(numerator, num)
            denominator = np.polymul(denominator, den)
        return signal.TransferFunction(np.trim_zeros(numerator, "f"), denominator)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous (A, B, C, D) of the cascade, sections connected in series (SISO)."""
        a = np.zeros((0, 0))
        b = np.zeros((0, 1))
        c = np.zeros((1, 0))
        d = np.ones((1, 1))
        for numerator, denominator in self.sections:
            a_i, b_i, c_i, d_i = signal.tf2ss(np.trim_zeros(numerator, "f"), denominator)
            n, m = a.shape[0], a_i.shape[0]
            a_new = np.zeros((n + m, n + m))
            a_new[:n, :n] = a
            a_new[n:, n:] = a_i
            a_new[n:, :n] = b_i @ c
            a, b, c, d = a_new, np.vstack([b, b_i @ d]), np.hstack([d_i @ c, c_i]), d_i @ d
        return a, b, c, d

    def discrete_sos(self, rate_hz: float) -> np.ndarray:
        """Second-order sections (``sosfilt`` layout) of the first-order-hold discretisation:
        a copy of the design made once per weighting and rate (:func:`_discrete_sos`; a
        sweep's runs at one rate share it: the design took 3.6 ms, a third of a run's KPIs).
        """
        return _discrete_sos(self, float(rate_hz)).copy()

    def design_discrete_sos(self, rate_hz: float) -> np.ndarray:
        """The design behind :meth:`discrete_sos`, every call anew.

        The whole cascade is discretised at once with ``cont2discrete(method="foh")``; its poles
        are exp(p T) of the continuous poles p, its zeros the finite invariant zeros of the
        discrete state space (generalised eigenvalues of the Rosenbrock pencil) and its gain is
        matched to the state space at rate/20. This avoids an ill-conditioned high-order
        polynomial and is equal to ``scipy.signal.lsim`` of the continuous cascade.
        """
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"the sampling rate must be positive, not {rate_hz!r} Hz")
        step_s = 1.0 / rate_hz
        a, b, c, d = self.state_space()
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), step_s, method="foh")
        order = ad.shape[0]
        continuous_poles = np.concatenate([np.roots(den) for _, den in self.sections])
        poles = np.exp(continuous_poles * step_s)
        pencil = np.block([[ad, bd], [cd, dd]])
        mass = np.zeros((order + 1, order + 1))
        mass[:order, :order] = np.eye(order)
        candidates = linalg.eigvals(pencil, mass)
        zeros = candidates[np.isfinite(candidates) & (np.abs(candidates) < 1e8)]
        if zeros.size != poles.size:
            raise ValueError(
                f"the {self.name} weighting at {rate_hz:g} Hz has {zeros.size} discrete zeros "
                f"for {poles.size} poles; it cannot be written as second-order sections"
            )
        z_ref = np.exp(2j * math.pi / 20.0)
        exact = (cd @ np.linalg.solve(z_ref * np.eye(order) - ad, bd) + dd)[0, 0]
        shape = np.prod(z_ref - zeros) / np.prod(z_ref - poles)
        gain = float(np.real(exact / shape))
        return signal.zpk2sos(zeros, poles, gain)

    def apply(self, samples: np.ndarray, rate_hz: float) -> np.ndarray:
        """Weighted signal of uniformly sampled ``samples`` (m/s^2) at ``rate_hz``.

        The filter starts from rest with the signal zero one sample before its first value.
        """
        values = np.asarray(samples, dtype=float)
        if values.ndim != 1:
            raise ValueError("the signal to weight must be one-dimensional")
        padded = np.concatenate([np.zeros(1), values])
        return signal.sosfilt(self.discrete_sos(rate_hz), padded)[1:]



@functools.lru_cache(maxsize=64)
def _discrete_sos(weighting: ContinuousWeighting, rate_hz: float) -> np.ndarray:
    return weighting.design_discrete_sos(rate_hz)  # callers get copies

def _second_order(frequency_hz: float, quality: float) -> tuple[float, float, float]:
    """Denominator s^2 + w s / Q + w^2 of a second-order section at ``frequency_hz``."""
    omega = 2.0 * math.pi * frequency_hz
    return (1.0, omega / quality, omega * omega)


def iso_wk_weighting() -> ContinuousWeighting:
    """ISO 2631-1 Wk (vertical whole-body vibration, seated), band limiting included."""
    w2 = 2.0 * math.pi * 100.0
    w3 = 2.0 * math.pi * 12.5
    w4 = 2.0 * math.pi * 12.5
    q4 = 0.63
    q_band = 1.0 / math.sqrt(2.0)
    high_pass: Section = ((1.0, 0.0, 0.0), _second_order(0.4, q_band))
    low_pass: Section = ((0.0, 0.0, w2 * w2), _second_order(100.0, q_band))
    # (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2) multiplied through by w4^2:
    transition: Section = ((0.0, w4 * w4 / w3, w4 * w4), (1.0, w4 / q4, w4 * w4))
    # (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) multiplied through by w6^2:
    upward_step: Section = (_second_order(2.37, 0.91), _second_order(3.35, 0.91))
    return ContinuousWeighting(
        name="iso_wk",
        description="ISO 2631-1 Wk (vertical, seated), band limit 0.4-100 Hz",
        sections=(high_pass, low_pass, transition, upward_step),
    )


PAPER_W_NUMERATOR = (81.89, 796.6, 1937.0, 0.1446)
PAPER_W_DENOMINATOR = (1.0, 80.0, 2264.0, 7172.0, 21196.0)


def paper_weighting() -> ContinuousWeighting:
    """The paper's comfort filter W(s) of eq. (91), from its ref. [58]."""
    zeros, poles, gain = signal.tf2zpk(PAPER_W_NUMERATOR, PAPER_W_DENOMINATOR)
    sos = signal.zpk2sos(zeros, poles, gain, analog=True)
    sections = tuple(
        (tuple(float(c) for c in row[:3]), tuple(float(c) for c in row[3:])) for row in sos
    )
    return ContinuousWeighting(
        name="paper_w",
        description="paper W(s), eq. (91)",
        sections=sections,  # type: ignore[arg-type]
    )


WEIGHTINGS: dict[str, ContinuousWeighting] = {
    "iso_wk": iso_wk_weighting(),
    "paper_w": paper_weighting(),
}
"""The available comfort weightings by name."""


def weighted_rms(samples: np.ndarray, rate_hz: float, weighting: ContinuousWeighting) -> float:
    """RMS in m/s^2 of ``samples`` (m/s^2 at ``rate_hz``) after ``weighting``, over all samples."""
    weighted = weighting.apply(samples, rate_hz)
    return float(np.sqrt(np.mean(weighted * weighted)))
