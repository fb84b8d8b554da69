"""Comfort weightings: ISO 2631-1 Wk against the standard's table, the paper's W(s), sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from pneusus_hil.analysis.weighting import (
    PAPER_W_DENOMINATOR,
    PAPER_W_NUMERATOR,
    WEIGHTINGS,
    iso_wk_weighting,
    paper_weighting,
)

# ISO 2631-1:1997 Table 3, weighting Wk (factor, the table lists it x 1000), nominal frequencies.
ISO_2631_TABLE_3_WK = {
    0.5: 0.418,
    1.0: 0.482,
    2.0: 0.531,
    4.0: 0.967,
    5.0: 1.039,
    6.3: 1.054,
    8.0: 1.036,
    10.0: 0.988,
    16.0: 0.768,
    31.5: 0.405,
    63.0: 0.186,
}


@pytest.mark.parametrize(("frequency_hz", "factor"), ISO_2631_TABLE_3_WK.items())
def test_wk_matches_iso_2631_table_3(frequency_hz: float, factor: float) -> None:
    # The table is rounded to three digits; allow one unit in the third digit.
    magnitude = float(np.abs(iso_wk_weighting().response(frequency_hz))[0])
    assert magnitude == pytest.approx(factor, abs=1e-3)


def test_wk_band_limits() -> None:
    wk = iso_wk_weighting()
    assert abs(wk.response(0.01)[0]) < 1e-3  # second-order high pass at 0.4 Hz
    assert abs(wk.response(1000.0)[0]) < 5e-3  # low pass at 100 Hz on top of the 1/f slope


def test_paper_w_is_eq_91() -> None:
    frequency_hz = np.array([0.1, 1.0, 4.0, 8.0, 30.0])
    omega = 2.0 * math.pi * frequency_hz
    _, expected = signal.freqs(PAPER_W_NUMERATOR, PAPER_W_DENOMINATOR, worN=omega)
    np.testing.assert_allclose(paper_weighting().response(frequency_hz), expected, rtol=1e-10)
    # The filter of ref. [58] peaks near ISO's 4-8 Hz sensitivity band.
    assert abs(expected[2]) > 0.9 and abs(expected[3]) > 0.9


@pytest.mark.parametrize("name", sorted(WEIGHTINGS))
def test_whole_transfer_function_equals_the_cascade(name: str) -> None:
    weighting = WEIGHTINGS[name]
    tf = weighting.transfer_function()
    frequency_hz = np.array([0.3, 2.0, 9.0, 40.0])
    _, expected = signal.freqs(tf.num, tf.den, worN=2.0 * math.pi * frequency_hz)
    np.testing.assert_allclose(weighting.response(frequency_hz), expected, rtol=1e-9)


@pytest.mark.parametrize("name", sorted(WEIGHTINGS))
@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 200.0])
@pytest.mark.parametrize("frequency_hz", [1.0, 4.0, 8.0])
def test_weighted_sine_rms_is_the_gain(name: str, rate_hz: float, frequency_hz: float) -> None:
    weighting = WEIGHTINGS[name]
    amplitude = 0.7
    times = np.arange(0.0, 12.0, 1.0 / rate_hz)
    weighted = weighting.apply(amplitude * np.sin(2.0 * math.pi * frequency_hz * times), rate_hz)
    steady = times >= 6.0  # whole periods, long after the 0.4 Hz high pass has settled
    rms = float(np.sqrt(np.mean(weighted[steady] ** 2)))
    expected = float(np.abs(weighting.response(frequency_hz))[0]) * amplitude / math.sqrt(2.0)
    assert rms == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("name", sorted(WEIGHTINGS))
@pytest.mark.parametrize("rate_hz", [1000.0, 200.0])
def test_discrete_filter_is_lsim_of_the_continuous_filter(name: str, rate_hz: float) -> None:
    # First-order hold: the sampled output of the continuous filter driven by the linear
    # interpolation of the samples, starting from rest one sample before the signal.
    weighting = WEIGHTINGS[name]
    samples = np.random.default_rng(5).standard_normal(1500)
    times = np.arange(samples.size + 1) / rate_hz
    _, reference, _ = signal.lsim(
        signal.StateSpace(*weighting.state_space()), np.concatenate([[0.0], samples]), times
    )
    np.testing.assert_allclose(
        weighting.apply(samples, rate_hz), reference[1:], atol=1e-8 * np.max(np.abs(reference))
    )


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match="sampling rate"):
        iso_wk_weighting().apply(np.zeros(10), 0.0)
    with pytest.raises(ValueError, match="one-dimensional"):
        iso_wk_weighting().apply(np.zeros((2, 3)), 100.0)
