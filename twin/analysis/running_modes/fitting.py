"""Resonances of a running record read as modes: found on the planes' cross-spectra,
separated by their shapes, each fitted as a second-order response, and tested against
the probe noise.

- **Shapes (frequency domain decomposition).** The planes' 2x2 cross-spectral matrix
  G(f) (x and y blocks averaged) is, near a mode, of rank one: its first singular vector
  is the mode's shape phi = (X_1, X_2) at the sensor planes. The first mode is at the
  largest first singular value in the band; its shape is the principal eigenvector of G
  summed over the bins about it. The second (a rigid rotor has two per direction) is at
  the largest power left once the first shape is projected out. r = X_2 / X_1: in phase
  (Re r > 0) cylindrical, against each other (Re r < 0) conical.
- **Modal spectra.** The modal filter W = [phi_1 phi_2]^-1 takes the planes to the modes'
  coordinates: S_k(f) = (W G W^H)_kk holds mode k alone (the other's part is filtered
  out), on a floor of (W N W^H)_kk, N the probes' white noise.
- **The fit.** Around its peak, over f_n (1 +- FIT_WIDTH zeta) (the bins clear of the
  rotation's lines), log S_k(f) is fitted by least squares with
      log( A |1 / (omega_n^2 - omega^2 + 2 j zeta omega_n omega)|^2 + floor ),
  the power spectrum of a second-order response to white force; a Welch average's log is
  unbiased in shape (its bias only moves A). The mode's frequency is the damped one,
  f_d = f_n sqrt(1 - zeta^2) (the model's Im(lambda) / 2 pi). Standard errors: the fit's
  covariance s^2 (J^T J)^-1 from its residual scatter, times the Hann window's
  equivalent noise bandwidth (1.5 bins: neighbouring bins are not independent).
- **The test.** A mode is claimed when the mean of S_k over its half-power band
  (f_d +- zeta f_n) stands above its noise floor beyond the chi-square quantile at
  P_FALSE (Bonferroni over the bands of the band searched), each segment's bin counting
  two degrees of freedom and neighbouring bins as one in ENBW; and when its fitted zeta
  lies within (ZETA_MIN, ZETA_MAX) and f_d within the band.
- **Whirl.** The same filter on each plane's x + j y: the power of mode k at +f (turning
  with the spin) against -f, over its half-power band: forward or backward when one is
  WHIRL_RATIO times the other, else "forward and backward" (an isotropic pair, both rung).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.analysis.diagnosis.judging import P_FALSE   # the chance that probe noise alone is claimed as a mode
from twin.analysis.quantiles import chi2_isf
from twin.analysis.running_modes.spectra import Spectra

ENBW_BINS = 1.5       # the Hann window's equivalent noise bandwidth, bins
FIT_WIDTH = 2.5       # the fit's half-width, in zeta f_n (half-power half-widths)
ZETA_MIN, ZETA_MAX = 0.003, 0.6
WHIRL_RATIO = 2.0     # one sense of whirl this many times the other's power names it
SHAPE_SUM_HZ = 2.0    # the least half-width (Hz) of the bins summed for a shape
START_ZETA = 0.1


@dataclass(frozen=True)
class ModeFit:
    """One mode read from the record: damped frequency f_d (Hz) and damping ratio zeta
    with standard errors; its shape r = X_2 / X_1 at the sensor planes (complex), whirl,
    the peak's height over the noise (the test's ratio and threshold)."""
    freq_hz: float
    freq_stderr_hz: float
    zeta: float
    zeta_stderr: float
    plane_ratio: complex
    whirl: str
    forward_share: float        # the mode's power at +f over that at +f and -f
    peak_over_noise: float      # the modal spectrum's mean over its half-power band / its floor
    threshold: float            # what that ratio must pass
    fitted_bins: int

    @property
    def shape(self) -> str:
        return "cylindrical" if self.plane_ratio.real > 0 else "conical"

    @property
    def claimed(self) -> bool:
        return self.peak_over_noise > self.threshold


def principal_shape(G: np.ndarray) -> np.ndarray:
    """The unit principal eigenvector of a Hermitian 2x2, phased so its first entry is real."""
    w, u = np.linalg.eigh(G)
    v = u[:, -1]
    return v * np.exp(-1j * np.angle(v[0])) if abs(v[0]) > 0 else v


def summed_near(spectra: Spectra, G: np.ndarray, f0: float, half_hz: float) -> np.ndarray:
    """G summed over the line-free bins within half_hz of f0."""
    near = (np.abs(spectra.f - f0) <= half_hz) & spectra.line_free
    return G[near].sum(axis=0)


def first_singular(G: np.ndarray) -> np.ndarray:
    """The largest eigenvalue of each bin's Hermitian G (bins, 2, 2)."""
    return np.linalg.eigvalsh(G)[:, -1]


def peak_frequency(spectra: Spectra, level: np.ndarray, band: tuple[float, float]) -> float:
    """The frequency of the largest of ``level`` (smoothed over 3 bins) in the band, line-free bins only."""
    smooth = np.convolve(level, np.ones(3) / 3, mode="same")
    inside = (spectra.f >= band[0]) & (spectra.f <= band[1]) & spectra.line_free
    return float(spectra.f[inside][np.argmax(smooth[inside])])


def mode_shapes(spectra: Spectra, band: tuple[float, float]) -> list[tuple[float, np.ndarray]]:
    """[(peak frequency Hz, shape)] of the two modes the planes can tell (FDD, module doc)."""
    G = spectra.planes()
    f1 = peak_frequency(spectra, first_singular(G), band)
    phi1 = principal_shape(summed_near(spectra, G, f1, max(SHAPE_SUM_HZ, 0.05 * f1)))
    other = np.array([-phi1[1].conj(), phi1[0].conj()])               # orthogonal to phi1
    left = np.real(np.einsum("i,fij,j->f", other.conj(), G, other))
    f2 = peak_frequency(spectra, left, band)
    phi2 = principal_shape(summed_near(spectra, G, f2, max(SHAPE_SUM_HZ, 0.05 * f2)))
    if abs(np.vdot(phi1, phi2)) ** 2 > 0.5:          # the same shape again: the second is what is left
        phi2 = other
    return [(f1, phi1), (f2, phi2)]


def modal_filter(shapes: list[np.ndarray]) -> np.ndarray:
    """W = [phi_1 phi_2]^-1: plane displacements to modal coordinates."""
    return np.linalg.inv(np.column_stack(shapes))


def modal_spectra(W: np.ndarray, G: np.ndarray) -> np.ndarray:
    """(modes, bins): the diagonal of W G W^H, m^2/Hz of each modal coordinate."""
    return np.real(np.einsum("ki,fij,kj->kf", W, G, W.conj()))


def plane_noise(spectra: Spectra) -> np.ndarray:
    """The planes' noise density (2x2 diagonal, x and y averaged), m^2/Hz."""
    n = spectra.noise_density
    return np.diag([0.5 * (n[0] + n[1]), 0.5 * (n[2] + n[3])]).astype(complex)


def second_order_log(params: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """log(A |H|^2 + floor), H = 1/(omega_n^2 - omega^2 + 2 j zeta omega_n omega);
    params (log A, log omega_n, log zeta, log floor)."""
    A, wn, z, c = np.exp(np.clip(params, -700.0, 700.0))
    return np.log(A / ((wn * wn - omega ** 2) ** 2 + (2 * z * wn * omega) ** 2) + c)


def fit_window(spectra: Spectra, f_n: float, zeta: float, band) -> np.ndarray:
    """The line-free bins within f_n (1 +- FIT_WIDTH zeta) and the band."""
    half = max(FIT_WIDTH * zeta * f_n, 3 * spectra.df)
    f = spectra.f
    return (np.abs(f - f_n) <= half) & (f >= band[0]) & (f <= band[1]) & spectra.line_free


def fit_second_order(spectra: Spectra, S: np.ndarray, floor: float, f0: float, band):
    """(params, covariance, bins used) of the second-order fit to the modal spectrum S
    about f0, Hz: three times, each on the window the one before gives."""
    from scipy.optimize import least_squares

    omega = 2 * np.pi * spectra.f
    f_n, zeta = f0, START_ZETA
    sol, use = None, None
    for _ in range(3):
        use = fit_window(spectra, f_n, zeta, band)
        w = omega[use]
        x0 = [math.log(max(float(np.max(S[use])), 1e-300) * (2 * zeta * (2 * np.pi * f_n) ** 2) ** 2),
              math.log(2 * np.pi * f_n), math.log(zeta), math.log(max(floor, 1e-300))]
        lo = [-np.inf, math.log(2 * np.pi * band[0]), math.log(ZETA_MIN), x0[3] - 10]
        hi = [np.inf, math.log(2 * np.pi * band[1]), math.log(ZETA_MAX), x0[3] + 20]
        x0 = np.clip(x0, np.add(lo, 1e-9), np.subtract(hi, 1e-9))
        sol = least_squares(lambda p: second_order_log(p, w) - np.log(S[use]), x0, bounds=(lo, hi), method="trf")
        f_n, zeta = math.exp(sol.x[1]) / (2 * np.pi), float(np.clip(math.exp(sol.x[2]), ZETA_MIN, ZETA_MAX))
    dof = max(int(np.sum(use)) - 4, 1)
    s2 = float(np.sum(sol.fun ** 2)) / dof
    cov = s2 * ENBW_BINS * np.linalg.pinv(sol.jac.T @ sol.jac)
    return sol.x, cov, int(np.sum(use))


def damped(params: np.ndarray, cov: np.ndarray) -> tuple[float, float, float, float]:
    """(f_d Hz, its standard error, zeta, its standard error) of the fit's (log omega_n, log zeta)."""
    wn, z = math.exp(params[1]), math.exp(params[2])
    fd = wn * math.sqrt(max(1 - z * z, 0.0)) / (2 * np.pi)
    # d f_d / d log omega_n = f_d; d f_d / d log zeta = -f_n z^2 / sqrt(1 - z^2)
    grad = np.array([fd, -wn / (2 * np.pi) * z * z / math.sqrt(max(1 - z * z, 1e-12))])
    c = cov[1:3, 1:3]
    return fd, float(math.sqrt(max(grad @ c @ grad, 0.0))), z, float(z * math.sqrt(max(c[1, 1], 0.0)))


def band_test(spectra: Spectra, S: np.ndarray, floor: float, fd: float, zeta: float, band) -> tuple[float, float]:
    """(mean of S / floor over the half-power band f_d +- zeta f_d, the threshold it must pass
    under noise alone: chi-square at P_FALSE over the band's count of such bands)."""
    half = max(zeta * fd, spectra.df)
    use = (np.abs(spectra.f - fd) <= half) & spectra.line_free
    if not np.any(use):
        return 0.0, math.inf
    ratio = float(np.mean(S[use])) / floor
    dof = 2 * spectra.segments * max(np.sum(use) / ENBW_BINS, 1.0)
    tries = max((band[1] - band[0]) / (2 * half), 1.0)
    return ratio, float(chi2_isf(P_FALSE / tries, dof) / dof)


def whirl_of(spectra: Spectra, W_k: np.ndarray, fd: float, zeta: float) -> tuple[str, float]:
    """(whirl, forward share) of the modal coordinate W_k z over the half-power band."""
    S = np.real(np.einsum("i,fij,j->f", W_k, spectra.whirl, W_k.conj()))
    half = max(zeta * fd, spectra.df)
    fw = float(np.sum(S[np.abs(spectra.whirl_f - fd) <= half]))
    bw = float(np.sum(S[np.abs(spectra.whirl_f + fd) <= half]))
    share = fw / (fw + bw) if fw + bw > 0 else 0.5
    if fw > WHIRL_RATIO * bw:
        return "forward", share
    if bw > WHIRL_RATIO * fw:
        return "backward", share
    return "forward and backward", share


def read_modes(spectra: Spectra, band: tuple[float, float]) -> list[ModeFit]:
    """Every mode the planes can tell in the band, fitted and tested (module doc), claimed or not."""
    found = mode_shapes(spectra, band)
    shapes = [phi for _, phi in found]
    W = modal_filter(shapes)
    S = modal_spectra(W, spectra.planes())
    floors = modal_spectra(W, plane_noise(spectra)[None])[:, 0]
    out = []
    for k, (f0, phi) in enumerate(found):
        params, cov, bins = fit_second_order(spectra, S[k], floors[k], f0, band)
        fd, sf, z, sz = damped(params, cov)
        ratio, threshold = band_test(spectra, S[k], floors[k], fd, z, band)
        valid = ZETA_MIN < z < ZETA_MAX and band[0] <= fd <= band[1] and np.isfinite(sf)
        whirl, share = whirl_of(spectra, W[k], fd, z)
        out.append(ModeFit(fd, sf, z, sz, complex(phi[1] / phi[0]), whirl, share, ratio,
                           threshold if valid else math.inf, bins))
    return sorted(out, key=lambda m: m.freq_hz)
