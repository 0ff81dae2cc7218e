"""The measured frequency responses of an injection record, with their uncertainty.

For each injected axis b (a column ``inj_<axis>_v`` or ``inj_<axis>_a``) and each response
channel c (the probes' signals y = K_t x, V, with K_t the machine file's sensor gain, as the
DAQ turned the probes' volts into metres; the coil currents i, A, where the record has them)
the response H_cb = Y_c / U_b is estimated at the signal's lines:

- a periodic signal (multisine, PRBS) of known period: the record cut into whole periods
  (the first dropped when there are at least three, for the transient), each period's
  discrete Fourier transform read at the lines, H = mean(Y) / U (periodic averaging: no
  leakage, the signal known exactly); the standard error se^2 = s^2 / (P |U|^2), s^2 the
  scatter of Y over the periods, sum |Y_p - mean(Y)|^2 / (P - 1), pooled over the line's own
  bin and the NEIGHBOURS bins either side that carry no line (the noise's spectrum smooth
  over a few bins): 2 (P - 1) (2 NEIGHBOURS + 1) degrees of freedom rather than 2 (P - 1),
  so that chi2 and the tests' thresholds hold with few periods;
- a stepped sine: each step's last STEP_KEPT of its dwell in SUB_BLOCKS blocks of whole
  cycles, each demodulated at the step's frequency; mean and standard error over the blocks;
- a signal whose period is not known: Welch's H1 = S_uy / S_uu (Hann windows, half
  overlap) at the bins where the signal has power, se^2 = |H|^2 (1 - gamma^2) / (n gamma^2)
  (Bendat and Piersol's random error of H1, two-sided), gamma^2 the coherence.

At speed the rotor's own response holds the rotation's lines (the unbalance's 1X and its
harmonics, the pull's k f +- f_slip), far above a test signal's response: they are fitted
on the record's rotor angle and subtracted first (twin.analysis.rotation_lines), and the
signal's lines within ROTATION_GUARD resolutions of one are left out.

se is the RMS of the complex error (E |H_est - H|^2 = se^2). A model is held to sigma^2 =
se^2 + (MODEL_RELATIVE_ERROR max|H|)^2, the max over the lines and the channels of a kind
(the probes', the currents'): the model's own floor, twin's linear loop against its MuJoCo
runs (their integration error is about 1.6e-4 of S at 16 steps a period of the top line,
where the probes' response is small), so that a noiseless simulated record is not held
tighter than the twin computes.

Each estimator's se comes from the scatter of its own averages, of ``noise_dof`` degrees
of freedom nu: 2 (P - 1) (2 NEIGHBOURS + 1) for periodic averaging, 2 (SUB_BLOCKS - 1)
for a stepped sine, 2 d / (1 + 2 rho^2) for Welch's d half-overlapping segments. With an error e circular Gaussian,
|e|^2 / se^2 is then F(2, nu) rather than chi-square(2) / 2: sigma takes se^2 nu / (nu - 2),
so that each line's 2 |e|^2 / sigma^2 has chi-square(2)'s mean 2, and its variance is
4 nu / (nu - 4) (``line_variance``, 4 for a known se); the tests' limits match both
moments (twin.analysis.quantiles.matched_chi2_isf). The 95% band of H is a disc about it of
radius ``band_factor`` sigma, sqrt(F_0.95(2, nu) (nu - 2) / nu): sqrt(ln 20) = 1.73 for
a known se.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from twin.analysis.quantiles import f_isf
from twin.analysis.records import frequencies
from twin.analysis.rotation_lines import far_from, line_centres_hz, line_frequencies, slip_angle, without_lines
from twin.analysis.welch import overlap_factor, segment_spectra, window
from twin.core.errors import MeasurementError
from twin.core.result import BEARING_AXES, CURRENTS, DISPLACEMENTS, INJECTIONS, injection_point

BAND_LEVEL = 0.95         # the confidence of a line's band
STEP_KEPT = 0.6          # the share of a step's dwell read (the rest lets the step's transient die)
SUB_BLOCKS = 4           # blocks a step's read part is cut into, for its scatter
WELCH_SEGMENT_S = 1.0    # s, Welch's segment when the period is not known
SIGNAL_POWER_SHARE = 1e-4  # a bin carries the signal when its power is above this share of the largest
WELCH_POWER_SHARE = 1e-2   # ... read by Welch's windows, whose leakage spreads each line over its neighbours
WELCH_MIN_SEGMENTS = 8     # Welch's averages, at least (its coherence from fewer is biased to 1)
REPEAT_TOLERANCE = 1e-2    # RMS change of a periodic signal from period to period, of its RMS, at most
MODEL_RELATIVE_ERROR = 1e-4  # the model's own floor, of the largest response of a kind (the module's docstring)
NEIGHBOURS = 4           # bins either side of a line (carrying none) whose scatter joins the line's own
ROTATION_GUARD = 2       # resolutions about a rotation line (k f + m f_slip) within which a line is left out
AT_REST_HZ = 0.5         # a shaft below this is at rest: no rotation lines (a tachometer's noise about 0)


@dataclass(frozen=True)
class Estimate:
    """What an estimator reads of one signal at its lines f_hz (n,): the responses H (n, c)
    per unit of the signal, their standard errors se (n, c), the averages and the degrees of
    freedom of se, and (a stepped sine) the steps too short to read."""
    f_hz: np.ndarray
    H: np.ndarray
    se: np.ndarray
    averages: int
    method: str                 # "periodic", "stepped" or "welch"
    noise_dof: float
    unread_steps_hz: tuple = ()

    def kept(self, lines: np.ndarray) -> "Estimate":
        """The estimate at the lines ``lines`` (a mask) only."""
        return replace(self, f_hz=self.f_hz[lines], H=self.H[lines], se=self.se[lines])


@dataclass(frozen=True)
class AxisResponses:
    """Measured responses to the signal of one injected axis: at the lines f_hz (n,), per
    unit of the signal (V or A), the probes' signals ``probes`` (n, 4) V and the coils'
    currents ``currents`` (n, 4) A (None without them), each with its standard error."""
    source: str
    axis: int
    at: str                     # "v": the sensor signal, "a": the coils' current
    f_hz: np.ndarray
    probes: np.ndarray
    probes_se: np.ndarray
    currents: np.ndarray | None
    currents_se: np.ndarray | None
    averages: int
    method: str                 # "periodic", "stepped" or "welch"
    rpm: float
    near_rotation: int = 0      # the signal's lines left out: within ROTATION_GUARD resolutions of a rotation line
    unread_steps_hz: tuple = ()  # a stepped sine's steps too short to read (Hz)
    noise_dof: float = math.inf  # degrees of freedom of the standard errors (the module's docstring)

    @property
    def se_inflation(self) -> float:
        """nu / (nu - 2): an estimated se^2's factor to the mean of the true error's."""
        return self.noise_dof / (self.noise_dof - 2) if math.isfinite(self.noise_dof) else 1.0

    @property
    def band_factor(self) -> float:
        """The 95% band's radius over sigma: sqrt(F_0.95(2, nu) / inflation)."""
        if not math.isfinite(self.noise_dof):
            return math.sqrt(-math.log(1 - BAND_LEVEL))
        return math.sqrt(float(f_isf(1 - BAND_LEVEL, 2, self.noise_dof)) / self.se_inflation)

    @property
    def line_variance(self) -> float:
        """The variance of one line's 2 |e|^2 / sigma^2 for a right model: 4 nu / (nu - 4)."""
        nu = self.noise_dof
        return 4 * nu / (nu - 4) if math.isfinite(nu) else 4.0

    @property
    def axis_name(self) -> str:
        return BEARING_AXES[self.axis]

    @property
    def sensitivity(self) -> np.ndarray | None:
        """S_bb = 1 + y_b / v_b of a signal at the sensor (None for one at the coils)."""
        return 1.0 + self.probes[:, self.axis] if self.at == "v" else None

    @property
    def probes_sigma(self) -> np.ndarray:
        """The probes' uncertainty a comparison holds them to: the standard error and the model's
        own floor, MODEL_RELATIVE_ERROR of the largest probe response over the lines, in quadrature."""
        return np.hypot(self.probes_se * math.sqrt(self.se_inflation), MODEL_RELATIVE_ERROR * np.abs(self.probes).max())

    @property
    def currents_sigma(self) -> np.ndarray | None:
        """The currents' uncertainty, as ``probes_sigma`` (the floor of the largest current response)."""
        if self.currents is None:
            return None
        return np.hypot(self.currents_se * math.sqrt(self.se_inflation),
                        MODEL_RELATIVE_ERROR * np.abs(self.currents).max())

    @property
    def sensitivity_sigma(self) -> np.ndarray | None:
        return self.probes_sigma[:, self.axis] if self.at == "v" else None

    @property
    def plant(self) -> np.ndarray | None:
        """The plant as the record sees it, y_b / i_b V/A: axis b's probe over its coil current,
        the other three loops closed (their currents answer too, so with the planes coupled by
        the rotor it is not the open-loop G_bb; None without currents)."""
        if self.currents is None or not np.any(self.currents[:, self.axis]):   # a dead coil channel: no plant
            return None
        return self.probes[:, self.axis] / self.currents[:, self.axis]

    @property
    def plant_sigma(self) -> np.ndarray | None:
        """First-order uncertainty of the plant (the ratio's two combined)."""
        if self.plant is None:
            return None
        y, i = self.probes[:, self.axis], self.currents[:, self.axis]
        return np.abs(y / i) * np.hypot(self.probes_sigma[:, self.axis] / np.abs(y),
                                        self.currents_sigma[:, self.axis] / np.abs(i))

    @property
    def coherence(self) -> np.ndarray:
        """gamma^2 of each channel at each line, (n, 4) for the probes or (n, 8) with the
        currents: |H|^2 / (|H|^2 + averages se^2), the share of the channel's power at the line
        that the signal explains. Welch's H1: its own coherence estimate exactly (se^2 =
        |H|^2 (1 - gamma^2) / (n gamma^2)); periodic and stepped: the same from the scatter of
        the periods or the blocks."""
        H, se = self.probes, self.probes_se
        if self.currents is not None:
            H, se = np.hstack([H, self.currents]), np.hstack([se, self.currents_se])
        power = np.abs(H) ** 2
        return power / np.maximum(power + self.averages * se ** 2, 1e-300)

    def channels(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, H, sigma) of every response channel: the probes' y1 ... then the currents'."""
        out = [(f"y_{d}", self.probes[:, k], self.probes_sigma[:, k]) for k, d in enumerate(DISPLACEMENTS)]
        if self.currents is not None:
            out += [(c, self.currents[:, k], self.currents_sigma[:, k]) for k, c in enumerate(CURRENTS)]
        return out


def injected_columns(record) -> list[str]:
    """The injection columns a record holds."""
    return [c for c in INJECTIONS if c in record]


def signal_facts(record, column: str) -> dict | None:
    """What the record's sidecar (meta "injection", twin simulate's) says of the signal in ``column``."""
    for signal in (record.meta.get("injection") or {}).get("signals", []):
        if signal.get("column") == column:
            return signal
    return None


def responses(record, sensor_gain: float, period_s: float | None = None) -> list[AxisResponses]:
    """The measured responses of every injected axis of ``record`` (a twin.core.result.Result
    as twin.analysis.measurement reads it, with the sidecar's facts in meta "injection" when
    it has them); ``sensor_gain`` K_t V/m turns the probes' metres back into volts.
    ``period_s``: the period of a periodic signal the sidecar does not describe (a DAQ's
    record), its lines then the bins of one period where the signal has power; without it
    such a signal is read by Welch's estimate."""
    columns = injected_columns(record)
    if not columns:
        raise MeasurementError(f"{record.meta.get('source', 'record')}: no injection column (inj_<axis>_v or "
                               f"inj_<axis>_a, docs/measurement-format.md): not an injection record")
    fs = 1.0 / float(np.median(np.diff(record.t)))
    outputs = [sensor_gain * record[d] for d in DISPLACEMENTS]
    if usable_currents(record):
        outputs += [record[c] for c in CURRENTS]
    outputs = np.array(outputs)
    rpm = float(np.median(record["speed_rpm"]))
    plans = {c: _facts(record, c, fs, period_s) for c in columns}
    at_speed = rpm / 60 > AT_REST_HZ and "theta" in record       # a record as measurement.read gives it
    shaft_hz, slip_hz = frequencies(record) if at_speed else (0.0, 0.0)
    rotation = _rotation_lines(record, plans, fs, shaft_hz, slip_hz) if at_speed else []
    if rotation:
        outputs = without_lines(outputs, record["theta"], slip_angle(record), rotation)
    centres = line_centres_hz(shaft_hz, slip_hz, rotation)
    out = []
    for column in columns:
        axis, at = injection_point(column)
        estimate = _estimate(record, column, plans[column], outputs, fs)
        clear = far_from(estimate.f_hz, centres, ROTATION_GUARD * _resolution_hz(estimate, plans[column], fs))
        if not clear.any():
            raise MeasurementError(f"{column}: every line of the signal sits beside a line of the rotation "
                                   f"(k x {shaft_hz:.4g} Hz): none is left to read")
        out.append(_axis_responses(record, axis, at, estimate.kept(clear), rpm, int((~clear).sum())))
    return out


def _estimate(record, column: str, facts: dict | None, outputs: np.ndarray, fs: float) -> Estimate:
    """The signal in ``column`` read by its kind's estimator: stepped, periodic, else Welch's."""
    u = record[column]
    if facts and facts.get("kind") == "stepped":
        return _stepped(record.t, u, outputs, facts)
    if facts and facts.get("period_s", 0) > 0:
        return _periodic(u, outputs, fs, facts["period_s"], facts["lines_hz"])
    return _welch(u, outputs, fs)


def _axis_responses(record, axis: int, at: str, e: Estimate, rpm: float, near_rotation: int) -> AxisResponses:
    """The estimate split into the probes' responses and (with the currents) the coils'."""
    currents = e.H.shape[1] == 8
    return AxisResponses(str(record.meta.get("source", "")), axis, at, e.f_hz, e.H[:, :4], e.se[:, :4],
                         e.H[:, 4:] if currents else None, e.se[:, 4:] if currents else None,
                         e.averages, e.method, rpm, near_rotation, tuple(e.unread_steps_hz), float(e.noise_dof))


def usable_currents(record) -> bool:
    """Whether the record has all four coil currents, each finite throughout (a gap would
    make every response NaN; the reader lets the currents have gaps)."""
    return all(c in record and np.all(np.isfinite(record[c])) for c in CURRENTS)


def _facts(record, column: str, fs: float, period_s: float | None) -> dict | None:
    """The signal's plan: the sidecar's, else a periodic one of ``period_s``, else None (Welch)."""
    facts = signal_facts(record, column)
    if facts is None and period_s:
        facts = {"period_s": period_s, "lines_hz": lines_with_power(record[column], fs, period_s)}
    return facts


def _rotation_lines(record, plans: dict, fs: float, shaft_hz: float, slip_hz: float) -> list[tuple[int, int]]:
    """The rotation's lines up to the signals' top line (Nyquist for a signal read by Welch)."""
    tops = [max(f["lines_hz"]) if f and f.get("lines_hz") else fs / 2 for f in plans.values()]
    return line_frequencies(shaft_hz, slip_hz, record.duration, max(tops)) if shaft_hz > 0 else []


def _resolution_hz(estimate: Estimate, facts: dict | None, fs: float) -> np.ndarray:
    """The estimate's frequency resolution at each of its lines: 1/period, Welch's bin, or the
    reciprocal of the length of one block of the line's step."""
    f_hz = estimate.f_hz
    if estimate.method == "periodic":
        return np.full(len(f_hz), 1.0 / facts["period_s"])
    if estimate.method == "stepped":
        dwell = dict(zip(facts["lines_hz"], np.subtract(facts["t_off"], np.maximum(facts["t_on"], 0.0))))
        return np.array([SUB_BLOCKS / (STEP_KEPT * dwell[f]) for f in f_hz])
    return np.full(len(f_hz), fs / _welch_length(fs, np.inf))


def lines_with_power(u, fs: float, period_s: float) -> list[float]:
    """The lines, Hz, of a periodic signal ``u`` of period ``period_s`` s: the bins of its
    periods' mean where its power is above SIGNAL_POWER_SHARE of the largest."""
    period = int(round(period_s * fs))
    count = len(u) // period
    if count < 1:
        raise MeasurementError(f"the record is shorter than the signal's period {period_s:g} s")
    periods = np.asarray(u)[:count * period].reshape(count, period)
    mean = periods.mean(axis=0)
    change = float(np.sqrt(np.mean((periods - mean) ** 2) / max(np.mean(mean ** 2), 1e-300)))
    if count >= 2 and change > REPEAT_TOLERANCE:
        raise MeasurementError(f"the signal does not repeat every {period_s:g} s: from period to period it changes "
                               f"by {100 * change:.2g}% of its RMS (a periodic signal's period is the DAQ's, or the "
                               "sidecar's)")
    power = np.abs(np.fft.rfft(mean)) ** 2
    bins = np.flatnonzero(power > SIGNAL_POWER_SHARE * power.max())
    return (bins[bins > 0] / period_s).tolist()


def _periodic(u, outputs, fs, period_s, lines_hz):
    period = int(round(period_s * fs))
    if abs(period - period_s * fs) > 1e-6 * period:
        raise MeasurementError(f"the signal's period {period_s:g} s is not a whole number of samples at {fs:g} Hz")
    count = len(u) // period
    if count < 2:
        raise MeasurementError(f"the record holds {count} period(s) of its signal ({period_s:g} s): periodic "
                               "averaging needs at least 2")
    first = 1 if count >= 3 else 0
    cut = slice(first * period, count * period)
    bins = np.round(np.asarray(lines_hz) * period_s).astype(int)
    U = np.fft.rfft(np.asarray(u)[cut].reshape(-1, period), axis=1)[:, bins].mean(axis=0)      # (n,)
    Y_all = np.fft.rfft(outputs[:, cut].reshape(len(outputs), -1, period), axis=2)             # (c, P, bins)
    P = Y_all.shape[1]
    H = (Y_all[:, :, bins].mean(axis=1) / U).T                                                 # (n, c)
    pooled = _pooled_bins(bins, Y_all.shape[2])
    scatter = np.sum(np.abs(Y_all - Y_all.mean(axis=1, keepdims=True)) ** 2, axis=1) / (P - 1)  # (c, bins)
    noise = np.array([scatter[:, group].mean(axis=1) for group in pooled])                    # (n, c)
    se = np.sqrt(noise / (P * np.abs(U)[:, None] ** 2))
    return Estimate(bins / period_s, H, se, P, "periodic", 2 * (P - 1) * (2 * NEIGHBOURS + 1))


def _pooled_bins(lines: np.ndarray, n_bins: int) -> list[np.ndarray]:
    """Each line's bin with the NEIGHBOURS bins nearest it on either side that carry no line
    (nor the mean): the bins whose scatter over the periods gives the noise at the line."""
    carried = np.zeros(n_bins, bool)
    carried[lines] = True
    carried[0] = True
    free = np.flatnonzero(~carried)
    out = []
    for b in lines:
        at = np.searchsorted(free, b)
        out.append(np.concatenate([[b], free[max(at - NEIGHBOURS, 0):at], free[at:at + NEIGHBOURS]]))
    return out


def _stepped(t, u, outputs, facts):
    f_out, H_out, se_out, unread = [], [], [], []
    fades = facts.get("fade_s", 0.0)
    fades = fades if isinstance(fades, list) else [float(fades)] * len(facts["lines_hz"])
    for f, t_on, t_off, fade in zip(facts["lines_hz"], facts["t_on"], facts["t_off"], fades):
        start, end = max(t_on + fade, float(t[0])), min(t_off - fade, float(t[-1]))   # at full amplitude
        start = end - STEP_KEPT * (end - start)
        cycles = int((end - start) * f) // SUB_BLOCKS
        if cycles < 1:          # the step too short for SUB_BLOCKS blocks of whole cycles at f
            unread.append(f)
            continue
        estimates = []
        for k in range(SUB_BLOCKS):
            a = start + k * cycles / f
            keep = (t >= a) & (t < a + cycles / f)
            phasor = np.exp(-2j * math.pi * f * t[keep])
            estimates.append((outputs[:, keep] @ phasor) / (np.asarray(u)[keep] @ phasor))
        estimates = np.array(estimates)                  # (blocks, c)
        f_out.append(f)
        H_out.append(estimates.mean(axis=0))
        se_out.append(np.sqrt(np.sum(np.abs(estimates - estimates.mean(axis=0)) ** 2, axis=0)
                              / (SUB_BLOCKS * (SUB_BLOCKS - 1))))
    if not f_out:
        raise MeasurementError("no step of the stepped sine holds whole cycles enough to read: a longer record "
                               "(--duration) or fewer steps (--inject-points)")
    return Estimate(np.array(f_out), np.array(H_out), np.array(se_out), SUB_BLOCKS, "stepped", 2 * (SUB_BLOCKS - 1),
                    tuple(unread))


def _welch_length(fs: float, samples: float) -> int:
    """Welch's segment, samples: a power of two near WELCH_SEGMENT_S, at most the record."""
    return int(min(samples, 2 ** round(math.log2(WELCH_SEGMENT_S * fs))))


def _welch(u, outputs, fs):
    n = _welch_length(fs, len(u))
    step = n // 2
    starts = range(0, len(u) - n + 1, step)
    if len(starts) < WELCH_MIN_SEGMENTS:
        need = (WELCH_MIN_SEGMENTS + 1) * step / fs
        raise MeasurementError(f"a signal read by Welch's estimate (no period known) needs {WELCH_MIN_SEGMENTS} "
                               f"segments of {n / fs:.3g} s, {need:.3g} s of record; this one holds "
                               f"{len(u) / fs:.3g} s (a periodic signal: give --period)")
    spectra = segment_spectra(np.vstack([u, outputs]), n)             # (d, bins, 1 + c): Hann, half-overlapping
    U, Y = spectra[:, :, 0], np.transpose(spectra[:, :, 1:], (0, 2, 1))
    Suu = np.mean(np.abs(U) ** 2, axis=0)
    keep = np.flatnonzero(Suu > WELCH_POWER_SHARE * Suu.max())
    keep = keep[keep > 0]
    Suy = np.mean(Y[:, :, keep] * np.conj(U[:, None, keep]), axis=0)
    Syy = np.mean(np.abs(Y[:, :, keep]) ** 2, axis=0)
    H = (Suy / Suu[keep]).T
    coherence = np.clip(np.abs(Suy) ** 2 / (Suu[keep] * Syy + 1e-300), 1e-12, 1.0).T
    d = len(spectra)
    effective = d / overlap_factor(window("hann", n))
    se = np.abs(H) * np.sqrt((1 - coherence) / (effective * coherence))
    return Estimate(keep * fs / n, H, se, d, "welch", 2 * effective)
