"""The output-only spectra of a running record: the probes with the rotation's lines
removed, and their cross-spectral density matrices.

Lines: every harmonic k f of the shaft frequency up to the band's top (and, where the
record resolves the slip, k f +- f_slip, the pull's), fitted by least squares on the
record's rotor angle theta and subtracted, so the 1X of tens of um leaves nothing that
leaks into a mode beside it; what is left is the random response and the probe noise.

Spectra: Welch's averages of Hann-windowed segments (half overlapping), one-sided, of
the four probes (``probes``, 4x4 per bin) and of each plane's x + j y (``whirl``, 2x2 per
bin, two-sided: positive frequencies turn with the spin, forward; negative ones against
it, backward). Units m^2/Hz."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.analysis.records import frequencies
from twin.analysis.rotation_lines import far_from, line_centres_hz, line_frequencies, slip_angle, without_lines
from twin.analysis.welch import segment_spectra, window

#: the frequency resolution aimed at, Hz: a tenth of the half-power width of a mode with
#: zeta 0.05 at 30 Hz, so the window's smoothing moves neither its peak nor its width
RESOLUTION_HZ = 0.6
#: the fewest segments an average holds (the segments shorten for a short record)
MIN_SEGMENTS = 8
#: bins beside a line that its Hann lobe may reach (masked from the fits)
LINE_GUARD_BINS = 2


@dataclass(frozen=True)
class Spectra:
    """Welch cross-spectral densities of a record's random part, m^2/Hz.

    ``f``: one-sided bins, Hz; ``probes``: (bins, 4, 4) of x1, y1, x2, y2; ``whirl_f``
    (two-sided, Hz, ascending) with ``whirl``: (bins, 2, 2) of z_j = x_j + j y_j;
    ``line_free``: the one-sided bins clear of the rotation's lines; ``segments``: the
    averages' count; ``noise_density``: the probes' white noise level (per channel)."""
    f: np.ndarray
    probes: np.ndarray
    whirl_f: np.ndarray
    whirl: np.ndarray
    line_free: np.ndarray
    segments: int
    noise_density: np.ndarray
    shaft_hz: float
    slip_hz: float

    @property
    def df(self) -> float:
        return float(self.f[1] - self.f[0])

    def planes(self) -> np.ndarray:
        """(bins, 2, 2): the two planes' cross-spectra, the x and y blocks averaged
        (an isotropic rotor's x and y motions are alike; m^2/Hz)."""
        p = self.probes
        return 0.5 * (p[:, 0::2, 0::2] + p[:, 1::2, 1::2])


def segment_length(n: int, fs: float) -> int:
    """A power of two near fs / RESOLUTION_HZ, short enough for MIN_SEGMENTS half-overlapping segments."""
    target = 2 ** int(round(np.log2(fs / RESOLUTION_HZ)))
    longest = 2 ** int(np.floor(np.log2(max(2 * n // (MIN_SEGMENTS + 1), 16))))
    return int(min(target, longest))


def cross_spectra(spec: np.ndarray, fs: float, nper: int, one_sided: bool) -> np.ndarray:
    """(bins, c, c): the segments' mean of X X^H, scaled to a density (m^2/Hz; one-sided
    doubled except at 0 Hz and Nyquist)."""
    w = window("hann", nper)
    G = np.einsum("sfi,sfj->fij", spec, spec.conj()) / (len(spec) * fs * np.sum(w * w))
    if one_sided:
        G[1:(nper + 1) // 2] *= 2
    return G


def clear_of_lines(f: np.ndarray, shaft_hz: float, slip_hz: float, lines, df: float) -> np.ndarray:
    """The bins farther than LINE_GUARD_BINS from every line k f + m f_slip (and 0 Hz)."""
    centres = np.concatenate([[0.0], line_centres_hz(shaft_hz, slip_hz, lines)])
    return far_from(np.abs(f), centres, LINE_GUARD_BINS * df)


def record_spectra(meas, top_hz: float) -> Spectra:
    """The Spectra of a record (twin.analysis.measurement's Result): its probes less the
    rotation's lines up to ``top_hz``."""
    from twin.analysis.signals import noise_floor

    fs = meas.fs
    shaft_hz, slip_hz = frequencies(meas)
    lines = line_frequencies(shaft_hz, slip_hz, meas.duration, top_hz) if shaft_hz > 0.5 else []
    x = meas.displacements()
    x = without_lines(x, meas["theta"], slip_angle(meas), lines) if lines else x - x.mean(axis=1, keepdims=True)
    nper = segment_length(x.shape[1], fs)
    spec = segment_spectra(x, nper)
    f = np.fft.rfftfreq(nper, 1 / fs)
    z = x[0::2] + 1j * x[1::2]
    zspec = segment_spectra(z, nper, two_sided=True)
    order = np.argsort(np.fft.fftfreq(nper, 1 / fs))
    return Spectra(f=f, probes=cross_spectra(spec, fs, nper, one_sided=True),
                   whirl_f=np.fft.fftfreq(nper, 1 / fs)[order],
                   whirl=cross_spectra(zspec, fs, nper, one_sided=False)[order],
                   line_free=clear_of_lines(f, shaft_hz, slip_hz, lines, fs / nper), segments=len(spec),
                   noise_density=noise_floor(x, fs) ** 2 * 2 / fs, shaft_hz=shaft_hz, slip_hz=slip_hz)
