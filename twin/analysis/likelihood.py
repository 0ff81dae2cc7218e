"""The likelihood ratio of two models of one record, under the record's own noise and the
model's own error budget.

A record is the model's lines, the model's error on them, and noise. The noise is
Gaussian with the record's local spectrum (twin.analysis.local_noise: coloured noise, rung
modes and drift where they are), under a white floor of the digits the twin's agreement
holds; the model's error is a relative error of each line it predicts (``ModelError``:
its agreement with MuJoCo and the independent plant, a wandering speed's quasi-static
change, a ramp's quasi-steady windows, and the keyphasor's timing, a phase 2 pi f dt at
frequency f). A line the model does not predict (f + f_slip when it holds no pull, 2X, a
tone) has no model error: a change there competes with the noise alone.

The statistic of a change from a base model to a fitted one is the rise of the log
likelihood, Lambda = l(fit) - l(base), twice the log of their likelihood ratio. Two forms:

- On lines (``line_statistic``, a steady record's harmonic evaluator): the projections
  b = B - G Y of the residual on the model's lines (B = E^H m, G = E^H E; Y the line
  coefficients) have covariance C = S^1/2 G S^1/2 + G E G, with S the local noise
  variance per sample at each line and E = diag(eps_n^2 |Y0_n|^2) the budget on the
  base's lines, so l(Y) = -b^H C^-1 b, per channel. Both models are read on one basis
  (the fit's omega shift; each its own rotor angle, which only turns its lines), where
  the residual outside the lines is the same for both. Lines closer than the record
  resolves are coupled by G and weighed together.
- In frequency (``spectral_change``, any evaluator's signals): the residuals' discrete
  Fourier transforms R, one-sided weights w_k, and per bin the variance
  V_k = N sigma^2(f_k) + eps(f_k)^2 |M0_k|^2 (M0 the base model's transform), so
  Lambda = sum_k w_k (|R0_k|^2 - |R1_k|^2) / V_k (Whittle's approximate likelihood of a
  stationary Gaussian series, Whittle 1953, with the bins independent; for white noise
  and no budget, the drop of the squared error over sigma^2, by Parseval).

Under the null (the base model right within its budget), Lambda of the best weighted fit
of p parameters is chi-square(p); a fit that minimises the plain squared error cannot do
better, so a test of Lambda against chi-square's quantile keeps its false-claim rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.analysis import signals as analysis
from twin.analysis.local_noise import LocalNoise

RCOND = 1e-12       # directions of a covariance weaker than this (relative) are left out of a solve


@dataclass(frozen=True)
class ModelError:
    """The model's own error budget in one record: each line it predicts is known to a
    relative error ``relative`` and, at frequency f, to the phase 2 pi f ``timing_s`` of
    the keyphasor's timing; a wandering speed adds a relative error ``wander`` that spreads
    within ``spread_hz`` of the line (the response's quasi-static change with the speed
    modulates it at the wander's own frequencies)."""
    relative: float
    timing_s: float
    wander: float = 0.0
    spread_hz: float = 0.0

    def budget(self, frequencies_hz, amplitudes: np.ndarray) -> np.ndarray:
        """The model's error, m, at each of the lines (or bins) at ``frequencies_hz`` whose
        amplitudes are ``amplitudes`` (channels, lines): its own relative error, and the
        wander's of the largest line within spread_hz."""
        f = np.asarray(frequencies_hz, float)
        amplitudes = np.abs(amplitudes)
        own = np.hypot(self.relative, 2 * np.pi * np.abs(f) * self.timing_s) * amplitudes
        if not self.wander:
            return own
        return np.hypot(own, self.wander * spread_max(f, amplitudes, self.spread_hz))


def spread_max(frequencies_hz: np.ndarray, amplitudes: np.ndarray, spread_hz: float) -> np.ndarray:
    """Per channel, the largest amplitude within spread_hz of each frequency: on a grid by
    a running maximum, on a few lines pair by pair."""
    f = np.asarray(frequencies_hz, float)
    if len(f) > 1 and np.allclose(np.diff(f), f[1] - f[0]):
        from scipy.ndimage import maximum_filter1d
        reach = int(round(spread_hz / (f[1] - f[0])))
        return maximum_filter1d(amplitudes, 2 * reach + 1, axis=-1, mode="nearest") if reach else amplitudes
    near = np.abs(f[:, None] - f[None, :]) <= spread_hz
    return np.max(np.where(near[None, :, :], amplitudes[:, None, :], 0.0), axis=-1)


@dataclass(frozen=True)
class RecordNoise:
    """What one record's tests weigh a change by: its local noise, a white floor under it
    (4,), m, the model's error budget, and the machine file's tolerances ("section.key" ->
    relative tolerance): each moves the predicted lines by what the value may be off by,
    and that move is counted as the model's error too."""
    local: LocalNoise
    white_floor: np.ndarray
    error: ModelError
    tolerances: dict = field(default_factory=dict)

    def variance_at(self, frequencies_hz) -> np.ndarray:
        """The noise variance per sample (4, len), m^2, at each frequency."""
        return self.local.variance_at(frequencies_hz) + self.white_floor[:, None] ** 2

    def perturbed(self, machine) -> list:
        """The machine with each toleranced value moved by its tolerance."""
        return [machine.with_value(name, value_of(machine, name) * (1 + tolerance))
                for name, tolerance in self.tolerances.items()]


def value_of(machine, name: str) -> float:
    section, _, key = name.partition(".")
    return float(machine[section][key])


@dataclass(frozen=True)
class Change:
    """What a fit changes against its base in one record (or several): the statistic
    Lambda, the drop of the plain squared error (m^2), the record's power over the same
    samples (m^2), and the change's size, the amplitude (0-pk, m) of a sinusoid of its mean
    power per channel."""
    statistic: float
    drop: float
    power: float
    size_m: float


def combined(changes: list[Change]) -> Change:
    """Several records' changes together: their statistics, drops and powers add (each
    record weighed by its own noise), the size is the largest record's."""
    return Change(sum(c.statistic for c in changes), sum(c.drop for c in changes), sum(c.power for c in changes),
                  max((c.size_m for c in changes), default=0.0))


def real_transform(x: np.ndarray) -> np.ndarray:
    """np.fft.rfft(x), the same values: scipy's transform, 2-3 times as fast at a length with
    large prime factors (a record of 133333 samples: 16 against 36 ms)."""
    import scipy.fft
    return scipy.fft.rfft(x, workers=1)


class BaseSpectrum:
    """A base model's side of ``spectral_change``, per channel: its residual's and its own
    transforms and each bin's variance, kept for every candidate fitted on top of it."""

    def __init__(self, measured: np.ndarray, base: np.ndarray, mask, fs: float, noise: RecordNoise,
                 tolerance_moves=()):
        self.measured, self.base, self.mask = measured, base, mask
        n = measured.shape[1]
        frequencies = np.fft.rfftfreq(n, 1.0 / fs)
        self.weights = np.full(len(frequencies), 2.0)
        self.weights[0] = 1.0
        if n % 2 == 0:
            self.weights[-1] = 1.0
        sigma2 = noise.variance_at(frequencies)
        self.R0, self.V, self.r0_power, self.power = [], [], [], []
        for c in range(measured.shape[0]):
            r0 = analysis.residual(measured[c:c + 1], base[c:c + 1], mask)[0]
            M0 = real_transform(analysis.residual(base[c:c + 1], np.zeros((1, n)), mask)[0])
            V = n * sigma2[c] + noise.error.budget(frequencies, np.abs(M0)[None, :])[0] ** 2
            for move in tolerance_moves:
                V = V + np.abs(real_transform(analysis.residual(move[c:c + 1], np.zeros((1, n)), mask)[0])) ** 2
            self.R0.append(real_transform(r0))
            self.V.append(np.maximum(V, 1e-300))
            self.r0_power.append(float(np.sum(r0 ** 2)))
            self.power.append(float(np.sum(analysis.residual(measured[c:c + 1], np.zeros((1, n)), mask) ** 2)))

    def change(self, fit: np.ndarray) -> Change:
        """The Change from the base to a fit's signals (4, N), m."""
        n = self.measured.shape[1]
        statistic = drop = changed = 0.0
        for c in range(self.measured.shape[0]):
            r1 = analysis.residual(self.measured[c:c + 1], fit[c:c + 1], self.mask)[0]
            R1 = real_transform(r1)
            statistic += float(np.sum(self.weights * (np.abs(self.R0[c]) ** 2 - np.abs(R1) ** 2) / self.V[c]))
            drop += self.r0_power[c] - float(np.sum(r1 ** 2))
            changed += float(np.sum((analysis.residual(self.base[c:c + 1], fit[c:c + 1], self.mask)[0]) ** 2))
        kept = n if self.mask is None else int(np.sum(self.mask))
        return Change(statistic, drop, sum(self.power), math.sqrt(2 * changed / (self.measured.shape[0] * max(kept, 1))))


def spectral_change(measured: np.ndarray, base: np.ndarray, fit: np.ndarray, mask, fs: float,
                    noise: RecordNoise, tolerance_moves=()) -> Change:
    """The Change from the base model's signals to the fit's (4, N), m, against the record
    ``measured`` (4, N) (``mask``: the kept samples), weighed in frequency; one channel at
    a time (a 10-minute record's transforms are large). ``tolerance_moves``: the base
    model's signals moved by each of the machine file's tolerances, less the base's."""
    return BaseSpectrum(measured, base, mask, fs, noise, tolerance_moves).change(fit)


def line_statistic(b0: np.ndarray, b1: np.ndarray, G: np.ndarray, Y0: np.ndarray, frequencies_hz: np.ndarray,
                   noise: RecordNoise, tolerance_moves=()) -> float:
    """Lambda from the projections of the base's and the fit's residuals on the lines,
    b0 and b1 (lines, 4), their Gram matrix G (lines, lines), the base's line coefficients
    Y0 (lines, 4), m, and the lines' frequencies (Hz, any sign); ``tolerance_moves``: the
    base's lines moved by each of the machine file's tolerances, less the base's (lines, 4),
    each counted as an independent error of the lines."""
    sigma = np.sqrt(noise.variance_at(frequencies_hz))              # (4, lines)
    budget = noise.error.budget(frequencies_hz, Y0.T) ** 2
    for move in tolerance_moves:
        budget = budget + np.abs(move.T) ** 2
    statistic = 0.0
    for c in range(b0.shape[1]):
        s = sigma[c]
        GE = G * budget[c][None, :]
        C = s[:, None] * G * s[None, :] + GE @ G.conj().T
        statistic += quadratic(C, b0[:, c]) - quadratic(C, b1[:, c])
    return float(statistic)


def quadratic(C: np.ndarray, b: np.ndarray) -> float:
    """b^H C^-1 b for a Hermitian positive semi-definite C, its directions weaker than
    RCOND of the strongest left out (lines the record does not resolve apart)."""
    values, vectors = np.linalg.eigh(0.5 * (C + C.conj().T))
    keep = values > RCOND * max(float(values.max()), 1e-300)
    z = vectors[:, keep].conj().T @ b
    return float(np.sum(np.abs(z) ** 2 / values[keep]))
