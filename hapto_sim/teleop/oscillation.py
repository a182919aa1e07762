"""Oscillation of the tool: the amplitude spectrum of its vertical tracking error.

Issue #13's acceptance for the payload gain schedule: with the string (47 kg) or the yoke
(33 kg) on the tool, the tool's vertical error spectrum has no peak above 1 mm at 2–6 Hz (the
first gains oscillated at 3.3 and 4 Hz). The spectrum is Welch's: the error e_z(t) = tip_z −
desired_z [m] of a whole run, cut into segments of :data:`SEGMENT` seconds overlapping by half,
each linearly detrended and Hann-windowed, their power spectra averaged, and scaled so that a
sinusoid of amplitude A that lasts the whole record reads A (``scaling="spectrum"``, amplitude
√(2·P)). The resolution is 1/SEGMENT = 0.5 Hz. A growing or sustained oscillation stands out;
the transients of picking up or setting down a load spread over the band and fall off with
frequency.

:func:`band_peak` reports the largest amplitude in the band, its frequency and whether it is a
local maximum of the spectrum (a peak) rather than the band's edge on a falling slope.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import welch

from hapto_sim.exceptions import InvalidParameter

FloatArray = NDArray[np.float64]

#: Welch segment length [s] (0.5 Hz resolution).
SEGMENT = 2.0
#: The band where the first gains oscillated with loads [Hz].
BAND: tuple[float, float] = (2.0, 6.0)


def error_spectrum(error: ArrayLike, dt: float) -> tuple[FloatArray, FloatArray]:
    """(frequencies [Hz], amplitude [same unit as ``error``]) of ``error`` sampled every ``dt``
    [s] (module docstring).

    Raises:
        InvalidParameter: fewer samples than one segment, or a non-finite sample.
    """
    x = np.asarray(error, dtype=np.float64).reshape(-1)
    n = int(round(SEGMENT / dt))
    if x.size < n:
        raise InvalidParameter(f"need at least {SEGMENT} s of samples, got {x.size * dt:.3f} s")
    if not np.all(np.isfinite(x)):
        raise InvalidParameter("the error has a non-finite sample")
    f, p = welch(
        x, fs=1.0 / dt, window="hann", nperseg=n, noverlap=n // 2, detrend="linear",
        scaling="spectrum",
    )  # fmt: skip
    return f, np.sqrt(2.0 * p)


class BandPeak(NamedTuple):
    """The largest spectral amplitude in a band."""

    amplitude: float
    """[unit of the signal]"""
    frequency: float
    """[Hz]"""
    is_peak: bool
    """True if it is a local maximum of the spectrum (higher than both neighbours)."""


def band_peak(freqs: ArrayLike, amplitude: ArrayLike, band: tuple[float, float] = BAND) -> BandPeak:
    """The largest amplitude with ``band[0] <= f <= band[1]`` (module docstring)."""
    f = np.asarray(freqs, dtype=np.float64)
    a = np.asarray(amplitude, dtype=np.float64)
    idx = np.flatnonzero((f >= band[0]) & (f <= band[1]))
    if idx.size == 0:
        raise InvalidParameter(f"no frequency in the band {band} Hz")
    k = int(idx[np.argmax(a[idx])])
    left = a[k - 1] if k > 0 else -np.inf
    right = a[k + 1] if k + 1 < a.size else -np.inf
    return BandPeak(float(a[k]), float(f[k]), bool(a[k] > left and a[k] > right))
