"""Welch's power spectral density, as scipy.signal.welch computes it (one-sided density,
each segment's mean removed, mean or median average), without importing scipy.signal:
its import costs half a second that a diagnosis would spend on three spectra.

P(f) = 2 |sum_n w_n x_n e^{-j 2 pi f n / fs}|^2 / (fs sum_n w_n^2) per segment (not
doubled at 0 Hz and at Nyquist), segments of ``nperseg`` samples ``nperseg - noverlap``
apart; a median average is divided by the median's bias for chi-square with two degrees
of freedom (scipy's ``_median_bias``, Welch 1967; Allen et al. 2012 for the median)."""
from __future__ import annotations

import numpy as np


def window(name: str, n: int) -> np.ndarray:
    """The periodic (DFT-even) ``hann`` or ``blackmanharris`` window of n samples."""
    phase = 2 * np.pi * np.arange(n) / n
    if name == "hann":
        return 0.5 - 0.5 * np.cos(phase)
    if name == "blackmanharris":
        return 0.35875 - 0.48829 * np.cos(phase) + 0.14128 * np.cos(2 * phase) - 0.01168 * np.cos(3 * phase)
    raise ValueError(f"unknown window {name!r}: hann or blackmanharris")


def median_bias(n_segments: int) -> float:
    """The median of n chi-square(2) values over their mean (their median-averaged level's bias)."""
    even = 2 * np.arange(1.0, (n_segments - 1) // 2 + 1)
    return float(1 + np.sum(1.0 / (even + 1) - 1.0 / even))


#: segments transformed at once: a 10-minute record's 1464 segments of 4096 at once took
#: 0.6 GB of copies, a chunk of them takes a few MB
SEGMENTS_AT_ONCE = 128


def welch(x: np.ndarray, fs: float, nperseg: int, window_name: str = "hann", noverlap: int | None = None,
          average: str = "mean") -> tuple[np.ndarray, np.ndarray]:
    """(f Hz, density (..., bins) in x's unit^2/Hz) along the last axis of ``x``: one
    signal at a time, SEGMENTS_AT_ONCE segments at a time (views until then)."""
    x = np.asarray(x, float)
    n = x.shape[-1]
    nperseg = int(min(nperseg, n))
    noverlap = nperseg // 2 if noverlap is None else int(noverlap)
    step = nperseg - noverlap
    count = (n - noverlap) // step
    w = window(window_name, nperseg)
    scale = 1.0 / (fs * np.sum(w * w))
    rows = x.reshape(-1, n)
    level = np.empty((len(rows), nperseg // 2 + 1))
    for r, row in enumerate(rows):
        segments = np.lib.stride_tricks.sliding_window_view(row, nperseg)[::step][:count]
        spectra = np.empty((count, nperseg // 2 + 1))
        for a in range(0, count, SEGMENTS_AT_ONCE):
            part = segments[a:a + SEGMENTS_AT_ONCE]
            part = (part - part.mean(axis=-1, keepdims=True)) * w
            spectra[a:a + len(part)] = np.abs(np.fft.rfft(part, axis=-1)) ** 2 * scale
        spectra[:, 1:(nperseg + 1) // 2] *= 2                       # one-sided: all but 0 Hz and Nyquist
        level[r] = np.median(spectra, axis=0) / median_bias(count) if average == "median" else spectra.mean(axis=0)
    return np.fft.rfftfreq(nperseg, 1.0 / fs), level.reshape(x.shape[:-1] + (nperseg // 2 + 1,))


def segment_spectra(x: np.ndarray, nper: int, two_sided: bool = False) -> np.ndarray:
    """(segments, bins, channels) Fourier transforms of x's (channels, N) Hann-windowed,
    half-overlapping segments, each less its mean."""
    step = nper // 2
    count = (x.shape[-1] - nper) // step + 1
    w = window("hann", nper)
    seg = np.lib.stride_tricks.sliding_window_view(x, nper, axis=-1)[:, ::step][:, :count]
    seg = (seg - seg.mean(axis=-1, keepdims=True)) * w
    spec = np.fft.fft(seg, axis=-1) if two_sided else np.fft.rfft(seg, axis=-1)
    return np.transpose(spec, (1, 2, 0))


def overlap_factor(w: np.ndarray) -> float:
    """1 + 2 rho^2, rho the correlation of half-overlapping segments under the window w (1/6
    for Hann's): the variance of a mean of d such segments is this over d (Welch 1967, for
    segments half overlapping)."""
    half = len(w) // 2
    rho = float(np.sum(w[:half] * w[half:2 * half]) / np.sum(w * w))
    return 1 + 2 * rho * rho
