"""Signal analysis in the field's conventions.

- NRMSE (docs/physics.md): sqrt of the mean over the four channels and all samples of
  (measured - model)^2, each channel de-meaned, over the same mean of measured^2.
- 1X: keyphasor-referenced, x(t) = A cos(theta_r - phi): amplitude A (0-pk, m; pk-pk
  is 2A) and phase lag phi from the keyphasor, increasing against rotation.
- Full spectrum of x + j y: forward whirl at positive, backward at negative frequency;
  a circular forward orbit of radius A shows as a line of height A at +f.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from twin.analysis.quantiles import chi2_isf, chi2_ppf
from twin.analysis.welch import welch
from twin.core.result import DISPLACEMENTS as CHANNELS   # the probe channels, in the order of every (4, N) array


def demean_in_place(a: np.ndarray, mask=None) -> np.ndarray:
    """``a`` (float, (..., N)) de-meaned over the kept samples in place, masked samples
    (mask False) set to zero: no copy of a long record is made."""
    if mask is None:
        a -= a.mean(axis=-1, keepdims=True)
        return a
    w = np.asarray(mask, float)
    a -= (a @ w)[..., None] / w.sum()
    a *= w
    return a


def residual(measured, model, mask=None) -> np.ndarray:
    """(measured - model), each channel de-meaned (over the kept samples): one new array."""
    return demean_in_place(np.subtract(measured, model, dtype=float), mask)


def demeaned(signals, mask=None) -> np.ndarray:
    """A copy of ``signals``, each channel de-meaned over the kept samples."""
    return demean_in_place(np.array(signals, float), mask)


def record_residual(meas, model: np.ndarray) -> np.ndarray:
    """The record's four probe channels less ``model`` (4, N), each de-meaned over the kept
    samples, built a channel at a time (no stacked copy of the record)."""
    out = np.empty(np.shape(model))
    for c, name in enumerate(CHANNELS):
        np.subtract(meas.channels[name], model[c], out=out[c])
    return demean_in_place(out, meas.mask)


def nrmse(measured: np.ndarray, model: np.ndarray, mask=None) -> float:
    """Overall NRMSE of (4, N) arrays (docs/physics.md error measure), over the kept samples."""
    m = demeaned(measured, mask)
    return float(np.sqrt(np.sum(residual(measured, model, mask) ** 2) / np.sum(m ** 2)))


def nrmse_channels(measured: np.ndarray, model: np.ndarray, mask=None) -> list[float]:
    """Per-channel NRMSE, each normalised by its own measured mean square."""
    m, r = demeaned(measured, mask), residual(measured, model, mask)
    return [float(np.sqrt(np.sum(b ** 2) / np.sum(a ** 2))) for a, b in zip(m, r)]


def noise_floor(signals: np.ndarray, fs: float) -> np.ndarray:
    """White-noise RMS of each channel, m: from the median of a Welch spectrum, which
    the few narrow rotor lines do not move, divided by the median's own bias.

    The bins of a Welch spectrum of white noise scatter about their mean (as chi-square
    with about 2K degrees of freedom for K segments), so their median lies below the mean:
    ln 2 of it for one segment (a unit white noise would read sigma 0.83 on a record of a
    few thousand samples), approaching it as K grows. ``median_bias`` measures that ratio
    on unit white noise of the same length through the same estimate, and the level is
    divided by it, so the noise RMS is unbiased for every record length."""
    nper = int(min(WELCH_SEGMENT, signals.shape[-1]))
    level = median_level(signals, fs, nper)              # one-sided density, m^2/Hz
    return np.sqrt(level / median_bias(signals.shape[-1], nper) * fs / 2)


WELCH_SEGMENT = 4096          # samples per Welch segment of the noise floor
ABOVE_ORDERS = 0.02           # the noise floor reads the spectrum above this fraction of fs


def median_level(signals: np.ndarray, fs: float, nper: int) -> np.ndarray:
    """Median over the bins above the rotor's orders of a median-averaged Welch spectrum."""
    f, p = welch(signals, fs, nper, average="median")
    return np.median(p[..., f > ABOVE_ORDERS * fs], axis=-1)


BIAS_SAMPLES = 2 ** 20        # white-noise samples median_bias averages over (at least),
BIAS_REPEATS = 16             # in at most this many records


@functools.lru_cache(maxsize=64)
def median_bias(n_samples: int, nper: int) -> float:
    """Mean of ``median_level`` over unit white noise of n_samples (fs = 2, so a unit
    variance is a unit density): the bias of the median as an estimate of the level.
    Deterministic (a fixed seed); records longer than 64 segments are measured on 64
    (the bias there is within 0.7% of 1 and changes by less than 0.1%). Averaged over
    enough records of that length to hold BIAS_SAMPLES (at most BIAS_REPEATS): its
    scatter is then 0.3% at 20 000 samples and 0.2% at 64 segments of 4096 (over seeds),
    a tenth of a per cent or less of the noise RMS."""
    return float(np.mean(median_level(unit_white(n_samples, nper, 20261216), 2.0, nper)))


def unit_white(n_samples: int, nper: int, seed: int) -> np.ndarray:
    """Unit white noise (repeats, n) that a bias is measured on: records of n_samples, or
    of 64 segments of nper when longer; as many as hold BIAS_SAMPLES (at most BIAS_REPEATS)."""
    n = int(min(n_samples, 64 * nper))
    repeats = int(min(BIAS_REPEATS, max(1, math.ceil(BIAS_SAMPLES / n))))
    return np.random.default_rng(seed).normal(size=(repeats, n))


def one_x(x: np.ndarray, theta: np.ndarray) -> complex:
    """Keyphasor-referenced 1X phasor X (m): x ~ Re(X e^{j theta}), over whole revolutions."""
    n = _whole_revs(theta)
    return complex(2 * np.mean(x[:n] * np.exp(-1j * theta[:n])))


def revolutions(theta: np.ndarray, per: int = 1) -> np.ndarray:
    """Index of the revolution (or group of ``per``) each sample falls in. A sample that
    closes a revolution to rounding (a revolution of a whole number of samples) opens the
    next one, so it is not counted twice."""
    return np.floor((theta - theta[0]) / (2 * np.pi * per) + 1e-9)


def _whole_revs(theta: np.ndarray) -> int:
    rev = revolutions(theta)
    full = int(rev[-1])
    if full < 1:
        return len(theta)
    return int(np.searchsorted(rev, full, side="left"))


def amplitude_phase(X: complex) -> tuple[float, float]:
    """(amplitude pk-pk m, phase lag deg in [0, 360)) of a 1X phasor."""
    return 2 * abs(X), float(np.degrees(-np.angle(X)) % 360.0)


def one_x_track(t, x, theta, revs_per_window: int = 1):
    """Complex 1X per window of whole revolutions: (t_mid s, X m), for envelopes and beats."""
    k = revolutions(theta, revs_per_window).astype(int)
    edges = np.nonzero(np.diff(k))[0] + 1
    starts, stops = edges[:-1], edges[1:]
    z = x * np.exp(-1j * theta)
    cs = np.concatenate([[0], np.cumsum(z)])
    n = stops - starts
    X = 2 * (cs[stops] - cs[starts]) / n
    tm = 0.5 * (t[starts] + t[stops - 1])
    return tm, X


def beat(t, X, f_max: float = 2.0, f_min: float | None = None) -> dict:
    """Beat of a complex 1X track X(t) ~ P + Q e^{j 2 pi f t}: frequency f (Hz, the slip
    frequency for the motor's pull) and depth (a_max - a_min)/(a_max + a_min) of |X|."""
    t = np.asarray(t) - t[0]
    T = t[-1] if len(t) > 1 else 1.0
    f_min = 0.25 / T if f_min is None else f_min
    X = X - 0  # copy
    def fit(f):
        E = np.column_stack([np.ones_like(t), np.exp(2j * np.pi * f * t)])
        c, *_ = np.linalg.lstsq(E, X, rcond=None)
        return float(np.sum(np.abs(X - E @ c) ** 2)), c
    grid = np.concatenate([np.linspace(f_min, f_max, 2000), -np.linspace(f_min, f_max, 2000)])
    errs = np.concatenate([_beat_errors(t, X, f_min, f_max, 2000), _beat_errors(t, X, -f_min, -f_max, 2000)])
    i = int(np.argmin(errs))
    lo, hi = grid[i] - (f_max - f_min) / 1999, grid[i] + (f_max - f_min) / 1999
    from scipy.optimize import minimize_scalar
    f = minimize_scalar(lambda f: fit(f)[0], bounds=(min(lo, hi), max(lo, hi)), method="bounded").x
    _, (P, Q) = fit(f)
    a, b = abs(P), abs(Q)
    return {"frequency_hz": float(abs(f)), "depth": float(min(a, b) / max(a, b)) if max(a, b) > 0 else 0.0,
            "carrier_m": float(a), "sideband_m": float(b)}


def _beat_errors(t, X, f0: float, f1: float, n: int, block: int = 200):
    """The squared error of the least-squares fit X ~ P + Q e^{j 2 pi f t} at each of the n
    frequencies f from f0 to f1 (np.linspace), from its normal equations: with N samples,
    A = sum X, B = sum X e^{-j w t} and S = sum e^{j w t}, the error is
    sum |X|^2 - (N (|A|^2 + |B|^2) - 2 Re(conj(A) S B)) / (N^2 - |S|^2).
    The exponentials of a block of frequencies are the previous block's times e^{-j w_block t}."""
    N, A, XX = len(t), complex(np.sum(X)), float(np.sum(np.abs(X) ** 2))
    f = np.linspace(f0, f1, n)
    df = f[1] - f[0] if n > 1 else 0.0
    E = np.exp(-2j * np.pi * np.outer(f[:block], t))      # (frequencies, samples)
    step = np.exp(-2j * np.pi * block * df * t)
    B, S = np.empty(n, complex), np.empty(n, complex)
    for k in range(0, n, block):
        m = min(block, n - k)
        B[k:k + m], S[k:k + m] = E[:m] @ X, np.conj(E[:m].sum(axis=1))
        E *= step
    det = N * N - np.abs(S) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        explained = (N * (abs(A) ** 2 + np.abs(B) ** 2) - 2 * np.real(np.conj(A) * S * B)) / det
    return np.where(det > 1e-9 * N * N, XX - explained, np.inf)


SPLIT_POINTS = 1 << 20     # padded_amplitude's transforms, at most: a longer one is taken in parts
SPLIT_BLOCK = 1 << 16      # and the record folded onto them this many samples at a time


def padded_amplitude(z: np.ndarray, w: np.ndarray, n: int, shift: bool = False,
                     one_sided: bool = False, out: np.ndarray | None = None) -> np.ndarray:
    """|DFT(z w, n)| / sum(w): the amplitude spectrum of z (N,), real or complex, under the
    window w (N,), zero-padded to n >= N points: all n bins in numpy's order (0, positive,
    negative frequency), in fftshift's (``shift``), or bins 0..n/2 (``one_sided``, those
    of np.fft.rfft for a real z). The values of np.abs(np.fft.fft(z * w, n)) / np.sum(w)
    to rounding (~1e-16 of the largest; ~1e-7 of itself into a float32 ``out``).

    A padded 10-minute record is 2^23-2^24 points, and the plain transform held the padded
    copy, its transform, the magnitudes and their shift at once (~0.8 GB). Here, for n a
    power of two past SPLIT_POINTS, the bins k = P m + r (P = n / M, M = SPLIT_POINTS) are
    taken one residue r at a time: Z[P m + r] = sum_j (z_j w_j e^{-2 pi i r j / n})
    e^{-2 pi i j m / M}, an M-point transform of the twiddled record folded modulo M. It
    needs the result and one M-point buffer, no more. ``out``: the array to write the
    result into (of its length; float32 halves a long record's)."""
    import scipy.fft
    N = len(z)
    if N > n:
        raise ValueError(f"padded_amplitude: {N} samples do not fit in {n} points")
    M = n
    if n & (n - 1) == 0:
        while M > SPLIT_POINTS:
            M //= 2
    P, B = n // M, min(M, SPLIT_BLOCK)
    out = np.empty(n // 2 + 1 if one_sided else n) if out is None else out
    y = np.empty(M, complex)
    for r in range(P):
        y[:] = 0.0
        base = np.exp((np.arange(B) * r % n) * (-2j * np.pi / n)) if r else None    # e^{-2 pi i r l / n}, l < B
        for j0 in range(0, N, B):
            j1 = min(j0 + B, N)
            part = z[j0:j1] * w[j0:j1]
            if r:
                part = part * base[:j1 - j0]
                part *= np.exp((j0 * r % n) * (-2j * np.pi / n))
            y[j0 % M:j0 % M + j1 - j0] += part
        scipy.fft.fft(y, overwrite_x=True, workers=1)
        mine = out[r::P]                            # the bins P m + r, in the order asked for
        if one_sided:
            np.abs(y[:len(mine)], out=mine, casting="same_kind")
        elif shift:                                 # fftshift: bin k sits at (k + n//2) mod n, so m at m + M//2
            np.abs(y[M - M // 2:], out=mine[:M // 2], casting="same_kind")
            np.abs(y[:M - M // 2], out=mine[M // 2:], casting="same_kind")
        else:
            np.abs(y, out=mine, casting="same_kind")
    out /= np.sum(w)
    return out


def full_spectrum(x, y, fs: float, pad: int = 4):
    """Full spectrum of x + j y (Hann window): (frequency Hz, amplitude m), both signs.
    The frequencies are a ``FrequencyAxis``, the array's values without building it (a
    10-minute record's is 2^24 points)."""
    z = np.empty(len(x), complex)
    z.real, z.imag = x, y
    z.real -= np.mean(x)
    z.imag -= np.mean(y)
    n = int(2 ** np.ceil(np.log2(len(z) * pad)))
    return FrequencyAxis(n, fs), padded_amplitude(z, np.hanning(len(z)), n, shift=True)


class FrequencyAxis:
    """The frequencies of an fftshifted spectrum of n (even) points at sampling rate fs, Hz:
    f[k] = (k - n/2) fs / n, the values of np.fft.fftshift(np.fft.fftfreq(n, 1/fs)). An
    index (or an index array) gives its frequencies, a comparison its mask, np.asarray
    all of them."""

    def __init__(self, n: int, fs: float):
        self.n, self.df = n, 1.0 / (n * (1.0 / fs))

    def __len__(self) -> int:
        return self.n

    def __array__(self, dtype=None, copy=None):
        f = np.arange(-(self.n // 2), self.n - self.n // 2) * self.df
        return f if dtype is None else f.astype(dtype)

    def __getitem__(self, k):
        if isinstance(k, slice) or np.asarray(k).dtype == bool:
            return np.asarray(self)[k]
        k = np.asarray(k)
        if np.any((k < -self.n) | (k >= self.n)):
            raise IndexError(f"index out of range for {self.n} frequencies")
        out = (np.where(k < 0, k + self.n, k) - self.n // 2) * self.df
        return float(out) if out.ndim == 0 else out

    def __lt__(self, v):
        return np.asarray(self) < v

    def __le__(self, v):
        return np.asarray(self) <= v

    def __gt__(self, v):
        return np.asarray(self) > v

    def __ge__(self, v):
        return np.asarray(self) >= v


def spectral_lines(f, A, *, n: int = 12, floor: float = 0.0, min_sep_hz: float = 0.0):
    """Largest local maxima of a spectrum: [(frequency Hz, amplitude m)], largest first."""
    pk = np.nonzero((A[1:-1] > A[:-2]) & (A[1:-1] >= A[2:]) & (A[1:-1] > floor))[0] + 1
    pk = pk[np.argsort(-A[pk])]
    out = []
    for i in pk:
        if all(abs(f[i] - g) > min_sep_hz for g, _ in out):
            out.append((float(f[i]), float(A[i])))
        if len(out) >= n:
            break
    return out


def label_frequency(fr: float, f_rot: float, f_slip: float, tol: float) -> str | None:
    """Name a full-spectrum frequency after the machine's known frequencies, or None."""
    cands = {"1X": f_rot, "-1X": -f_rot, "2X": 2 * f_rot, "-2X": -2 * f_rot, "3X": 3 * f_rot,
             "-3X": -3 * f_rot, "f + f_slip": f_rot + f_slip, "-(f + f_slip)": -(f_rot + f_slip),
             "1X - f_slip": f_rot - f_slip, "1X + 2 f_slip": f_rot + 2 * f_slip,
             "3X + 2 f_slip": 3 * f_rot + 2 * f_slip, "-(3X + 2 f_slip)": -(3 * f_rot + 2 * f_slip),
             "f_slip": f_slip, "-f_slip": -f_slip}
    name, best = None, tol
    for k, v in cands.items():
        if abs(fr - v) <= best:
            name, best = k, abs(fr - v)
    return name


LOCAL_BINS = 15               # half-width, in bins, of the running median of the local noise level


def local_noise_rms(residual: np.ndarray, fs: float, freqs_hz) -> np.ndarray:
    """White-equivalent noise RMS of each channel, m, as it is near the frequencies
    ``freqs_hz``: the largest there of a running median (over 2 LOCAL_BINS + 1 bins, so the
    narrow lines of the residual do not move it) of a median-averaged Welch spectrum with
    a Blackman-Harris window (its sidelobes leave no leakage of a line beyond a few bins).
    Coloured noise (1/f, or a band near the rotor's orders) reads as it is where the model's
    lines are, rather than as the white level above the orders. Unbiased like noise_floor."""
    n = residual.shape[-1]
    nper = int(min(WELCH_SEGMENT, 2 ** int(np.log2(max(n // 2, 256)))))
    f, smooth = running_median_spectrum(residual, fs, nper)
    bins = np.unique(np.clip(np.round(np.abs(np.asarray(freqs_hz, float)) / (f[1] - f[0])).astype(int),
                             1, len(f) - 1))
    level = smooth[:, bins].max(axis=1)
    return np.sqrt(level / local_median_bias(n, nper) * fs / 2)


@functools.lru_cache(maxsize=64)
def local_median_bias(n_samples: int, nper: int) -> float:
    """The running median's mean level on unit white noise (fs = 2): its bias."""
    _, smooth = running_median_spectrum(unit_white(n_samples, nper, 20261217), 2.0, nper)
    return float(np.mean(smooth[:, LOCAL_BINS:-LOCAL_BINS]))


def running_median_spectrum(signals: np.ndarray, fs: float, nper: int) -> tuple[np.ndarray, np.ndarray]:
    """(f Hz, density m^2/Hz): a median-averaged Blackman-Harris Welch spectrum, smoothed by a
    running median over 2 LOCAL_BINS + 1 bins."""
    from scipy.ndimage import median_filter

    f, p = welch(signals, fs, nper, window_name="blackmanharris", average="median")
    return f, median_filter(p, size=(1, 2 * LOCAL_BINS + 1), mode="nearest")


WHITE_P = 1e-3                # false-alarm probability of the whiteness test, whole spectrum
WHITE_BANDS = 16              # bands of the test for colour, equal in width up to Nyquist


def line_frequency(x: np.ndarray, fs: float, near_hz: float, width_hz: float) -> float:
    """The frequency, Hz, of the largest line of ``x`` within ``width_hz`` of ``near_hz``:
    the peak of its whole-record Hann spectrum, zero-padded 4x (a Welch bin only says
    where to look)."""
    n = len(x)
    nfft = 4 * int(2 ** np.ceil(np.log2(n)))
    df = 1.0 / (nfft * (1 / fs))                          # np.fft.rfftfreq's step
    k = np.arange(max(int((near_hz - width_hz) / df) - 1, 0), min(int((near_hz + width_hz) / df) + 2, nfft // 2 + 1))
    f = k * df
    near = np.abs(f - near_hz) <= width_hz
    if not np.any(near):
        return near_hz
    amplitude = padded_amplitude(x - x.mean(), np.hanning(n), nfft, one_sided=True)
    return float(f[near][np.argmax(amplitude[k[near]])])


def whiteness(residual: np.ndarray, fs: float, name_line=None) -> tuple[bool, str]:
    """Is the residual (4, N) white noise? Its Welch spectrum (Hann, segments apart, so K
    segments give each bin chi-square with 2K degrees of freedom about its level) against
    the chi-square band: no bin above the band's top (Bonferroni over the bins: a line is
    left) and no band of WHITE_BANDS whose mean lies outside its own, narrower band
    (colour is left). The level is the noise floor's (median, bias-corrected). Returns
    (white, what is left in words). ``name_line(f Hz)``, if given, says what a line at f
    is (or None), and the words say it after the line's."""
    n = residual.shape[-1]
    nper = int(min(WELCH_SEGMENT, 2 ** int(np.log2(max(n // 8, 64)))))
    f, p = welch(residual, fs, nper, noverlap=0)
    k = max(n // nper, 1)
    level = noise_floor(residual, fs)[:, None] ** 2 * 2 / fs
    ratio = p[:, 1:] / np.maximum(level, 1e-300)          # each bin chi2(2K)/(2K) if white
    f = f[1:]
    top = chi2_isf(WHITE_P / ratio.size, 2 * k) / (2 * k)
    if np.any(ratio > top):
        c, i = np.unravel_index(np.argmax(ratio), ratio.shape)
        at = line_frequency(residual[c], fs, f[i], fs / nper)
        what = name_line(at) if name_line else None
        return False, (f"{'a peak' if what else 'a line'} at {at:.3f} Hz ({CHANNELS[c]}, "
                       f"{10 * np.log10(ratio[c, i]):.0f} dB above the noise floor)" + (f": {what}" if what else ""))
    edges = np.linspace(0, len(f), WHITE_BANDS + 1).astype(int)
    bands = np.column_stack([ratio[:, a:b].mean(axis=1) for a, b in zip(edges[:-1], edges[1:])])
    bands = bands / np.median(bands, axis=1, keepdims=True)
    dof = k * np.diff(edges)        # half of 2K per bin: neighbouring Hann bins are correlated
    lo, hi = chi2_ppf(WHITE_P / (2 * bands.size), dof) / dof, chi2_isf(WHITE_P / (2 * bands.size), dof) / dof
    outside = (bands > hi) | (bands < lo)
    if np.any(outside):
        c, j = np.unravel_index(np.argmax(np.abs(np.log(bands)) * outside), bands.shape)
        return False, (f"coloured noise: {10 * np.log10(bands[c, j]):+.1f} dB against the other bands at "
                       f"{f[edges[j]]:.0f}-{f[edges[j + 1] - 1]:.0f} Hz ({CHANNELS[c]})")
    return True, "white noise"
