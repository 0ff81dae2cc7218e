"""The measured frequency responses of an injection record, with their uncertainty.

For each injected axis b (a column ``inj_<axis>_v`` or ``inj_<axis>_a``) and each response
channel c (the probes' signals y = K_t x, V, with K_t the machine file's sensor gain, as the
DAQ turned the probes' volts into metres; the coil currents i, A, where the record has them)
the response H_cb = Y_c / U_b is estimated at the signal's lines:

- a periodic signal (multisine, PRBS) of known period: the record cut into whole periods
  (the first dropped when there are at least three, for the transient), each period's
  discrete Fourier transform read at the lines, H = mean(Y) / mean(U) (periodic averaging:
  no leakage, the signal known exactly); the standard error from the scatter of the periods'
  own estimates, se^2 = sum |H_p - H|^2 / (P (P - 1));
- a stepped sine: each step's last STEP_KEPT of its dwell in SUB_BLOCKS blocks of whole
  cycles, each demodulated at the step's frequency; mean and standard error over the blocks;
- a signal whose period is not known: Welch's H1 = S_uy / S_uu (Hann windows, half
  overlap) at the bins where the signal has power, se^2 = |H|^2 (1 - gamma^2) / (n gamma^2)
  (Bendat and Piersol's random error of H1, two-sided), gamma^2 the coherence.

se is the RMS of the complex error (E |H_est - H|^2 = se^2); the 95% band of H is a disc of
radius BAND_FACTOR se about it (a circular Gaussian error: |error|^2 / se^2 is chi-square of
2 degrees over 2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.core.errors import MeasurementError
from twin.core.result import BEARING_AXES, CURRENTS, DISPLACEMENTS, INJECTIONS

BAND_FACTOR = math.sqrt(-2 * math.log(0.05))  # 2.45: the 95% radius of a circular Gaussian error, in se
STEP_KEPT = 0.6          # the share of a step's dwell read (the rest lets the step's transient die)
SUB_BLOCKS = 4           # blocks a step's read part is cut into, for its scatter
WELCH_SEGMENT_S = 1.0    # s, Welch's segment when the period is not known
SIGNAL_POWER_SHARE = 1e-4  # a bin carries the signal when its power is above this share of the largest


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

    @property
    def axis_name(self) -> str:
        return BEARING_AXES[self.axis]

    @property
    def sensitivity(self) -> np.ndarray | None:
        """S_bb = 1 + y_b / v_b of a signal at the sensor (None for one at the coils)."""
        return 1.0 + self.probes[:, self.axis] if self.at == "v" else None

    @property
    def sensitivity_se(self) -> np.ndarray | None:
        return self.probes_se[:, self.axis] if self.at == "v" else None

    @property
    def plant(self) -> np.ndarray | None:
        """The plant from axis b's coil current to its probe, y_b / i_b V/A (None without currents)."""
        if self.currents is None:
            return None
        return self.probes[:, self.axis] / self.currents[:, self.axis]

    @property
    def plant_se(self) -> np.ndarray | None:
        """First-order standard error of the plant (the ratio's two errors combined)."""
        if self.currents is None:
            return None
        y, i = self.probes[:, self.axis], self.currents[:, self.axis]
        return np.abs(y / i) * np.hypot(self.probes_se[:, self.axis] / np.abs(y), self.currents_se[:, self.axis] / np.abs(i))

    def channels(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, H, se) of every response channel: the probes' y1 ... then the currents'."""
        out = [(f"y_{d}", self.probes[:, k], self.probes_se[:, k]) for k, d in enumerate(DISPLACEMENTS)]
        if self.currents is not None:
            out += [(c, self.currents[:, k], self.currents_se[:, k]) for k, c in enumerate(CURRENTS)]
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


def responses(record, sensor_gain: float) -> list[AxisResponses]:
    """The measured responses of every injected axis of ``record`` (a twin.core.result.Result
    as twin.analysis.measurement reads it, with the sidecar's facts in meta "injection" when
    it has them); ``sensor_gain`` K_t V/m turns the probes' metres back into volts."""
    columns = injected_columns(record)
    if not columns:
        raise MeasurementError(f"{record.meta.get('source', 'record')}: no injection column (inj_<axis>_v or "
                               f"inj_<axis>_a, docs/measurement-format.md): not an injection record")
    fs = 1.0 / float(np.median(np.diff(record.t)))
    outputs = [sensor_gain * record[d] for d in DISPLACEMENTS]
    if all(c in record for c in CURRENTS):
        outputs += [record[c] for c in CURRENTS]
    outputs = np.array(outputs)
    rpm = float(np.median(record["speed_rpm"]))
    out = []
    for column in columns:
        axis, at = BEARING_AXES.index(column[4:-2]), column[-1]
        facts = signal_facts(record, column)
        if facts and facts.get("kind") == "stepped":
            f, H, se, n, method = _stepped(record.t, record[column], outputs, facts)
        elif facts and facts.get("period_s", 0) > 0:
            f, H, se, n, method = _periodic(record[column], outputs, fs, facts["period_s"], facts["lines_hz"])
        else:
            f, H, se, n, method = _welch(record[column], outputs, fs)
        has_currents = len(outputs) == 8
        out.append(AxisResponses(str(record.meta.get("source", "")), axis, at, f, H[:, :4], se[:, :4],
                                 H[:, 4:] if has_currents else None, se[:, 4:] if has_currents else None,
                                 n, method, rpm))
    return out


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
    U = np.fft.rfft(np.asarray(u)[cut].reshape(-1, period), axis=1)[:, bins]          # (P, n)
    Y = np.fft.rfft(outputs[:, cut].reshape(len(outputs), -1, period), axis=2)[:, :, bins]   # (c, P, n)
    P = U.shape[0]
    H = (Y.mean(axis=1) / U.mean(axis=0)).T                                              # (n, c)
    each = Y / U[None]
    se = np.sqrt(np.sum(np.abs(each - H.T[:, None, :]) ** 2, axis=1) / (P * (P - 1))).T
    return bins / period_s, H, se, P, "periodic"


def _stepped(t, u, outputs, facts):
    f_out, H_out, se_out = [], [], []
    for f, t_on, t_off in zip(facts["lines_hz"], facts["t_on"], facts["t_off"]):
        start, end = max(t_on, float(t[0])), min(t_off, float(t[-1]))
        start = end - STEP_KEPT * (end - start)
        cycles = int((end - start) * f) // SUB_BLOCKS
        if cycles < 1:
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
        raise MeasurementError("no step of the stepped sine holds whole cycles enough to read")
    return np.array(f_out), np.array(H_out), np.array(se_out), SUB_BLOCKS, "stepped"


def _welch(u, outputs, fs):
    n = min(len(u), int(2 ** round(math.log2(WELCH_SEGMENT_S * fs))))
    step = n // 2
    starts = range(0, len(u) - n + 1, step)
    window = np.hanning(n)
    U = np.array([np.fft.rfft(window * np.asarray(u)[s:s + n]) for s in starts])                  # (d, bins)
    Y = np.array([np.fft.rfft(window * outputs[:, s:s + n], axis=1) for s in starts])            # (d, c, bins)
    Suu = np.mean(np.abs(U) ** 2, axis=0)
    keep = np.flatnonzero(Suu > SIGNAL_POWER_SHARE * Suu.max())
    keep = keep[keep > 0]
    Suy = np.mean(Y[:, :, keep] * np.conj(U[:, None, keep]), axis=0)
    Syy = np.mean(np.abs(Y[:, :, keep]) ** 2, axis=0)
    H = (Suy / Suu[keep]).T
    coherence = np.clip(np.abs(Suy) ** 2 / (Suu[keep] * Syy + 1e-300), 1e-12, 1.0).T
    d = len(starts)
    se = np.abs(H) * np.sqrt((1 - coherence) / (d * coherence))
    return keep * fs / n, H, se, d, "welch"
