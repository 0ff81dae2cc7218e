"""The evidence for a candidate in words, what else would explain the record as well as
the verdict does, and the lines the final model leaves unexplained."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from twin.analysis import signals as analysis
from twin.analysis.compare import frequencies
from twin.analysis.diagnosis.fitting import Fit, fit_candidate
from twin.analysis.diagnosis.judging import judge
from twin.analysis.diagnosis.problem import Held, Problem
from twin.analysis.evaluate import is_steady
from twin.analysis.local_noise import LocalNoise
from twin.analysis.signals import CHANNELS
from twin.effects import lookup

MAX_LINES = 6        # lines compared for the evidence, at most,
LINE_SHARE = 0.1     # each at least this share of the largest change,
LINE_MIN_M = 1e-9    # and above this, m
SAID_LINES = 3       # lines named in the evidence


def evidence(problem, base_extra: dict, fit: Fit, base_shift) -> str:
    """The lines the effect changes most (against the model with ``base_extra``, aligned by
    ``base_shift``), in words: in the one record, or in the first of several whose residual
    shows them."""
    base_names = problem.names_with(base_extra)
    said = [record_evidence(part, base_extra, replace(fit, shift=shift), base)
            for part, shift, base in zip(problem.parts, problem.split(fit.names, fit.shift),
                                         problem.split(base_names, base_shift))]
    if len(said) == 1:
        return said[0][1]
    shown = [(part, text) for part, (lines, text) in zip(problem.parts, said) if lines]
    part, text = shown[0] if shown else (problem.parts[0], said[0][1])
    return f"in {part.meas.meta.get('source')} ({len(shown)} of {len(said)} records show it): {text}"


def record_evidence(problem: Problem, base_extra: dict, fit: Fit, base_shift) -> tuple[list, str]:
    """(the lines the measured residual shows, the evidence in words) in one record: the
    lines the fit changes (both models at its alignment), among those the residual of the
    model with ``base_extra`` at its own alignment ``base_shift`` shows (the same for every
    candidate of a round)."""
    cls = lookup(fit.effect)
    what = cls.signature or (cls.__doc__ or fit.effect).strip().splitlines()[0]
    evaluator = problem.evaluator(fit.names)
    evaluator.set_shift(fit.shift)
    before = evaluator.lines(problem.machine_with(base_extra), problem.names_with(base_extra))
    if before is None:      # a model known only in time
        return [], f"fitted by MuJoCo runs over {evaluator.meas.duration:.1f} s: {what}"
    after = evaluator.lines(problem.machine_with(fit.params), fit.names)
    if len(base_shift) == evaluator.n_shift:     # the base model on the same evaluator
        evaluator.set_shift(base_shift)
    residual = analysis.record_residual(evaluator.meas, evaluator.signals(problem.machine_with(base_extra),
                                                                          problem.names_with(base_extra)))
    lines = shown_by(residual, evaluator.meas, changed_lines(problem, before, after))
    if not lines:
        return [], f"the residual shows none of the lines it changes above the noise: {what}"
    return lines, f"{describe_changes(fit.effect, lines, *frequencies(problem.meas))}: {what}"


#: a line counts as shown by the residual when its amplitude there is this many times the
#: noise's own scatter at one frequency (a false line at p ~ 1e-4 per line)
SHOWN_SIGMAS = 4.5


def shown_by(residual: np.ndarray, meas, lines: list[tuple[str, float, float]]) -> list[tuple[str, float]]:
    """(label, amplitude m) of the changed ``lines`` (label, frequency Hz, change m) that the
    measured residual (4, N) shows: its full-spectrum amplitude at the line's frequency in
    either plane, above SHOWN_SIGMAS times the noise's scatter there. The evidence then
    says what the record shows, not what the fitted model changes."""
    weights = np.ones(residual.shape[1]) if meas.mask is None else meas.mask.astype(float)
    n = weights.sum()
    planes = np.vstack([residual[0] + 1j * residual[1], residual[2] + 1j * residual[3]])
    scatter = np.sqrt(np.sum(np.abs(planes) ** 2 * weights, axis=1) / n / n)
    out = []
    for label, frequency_hz, _ in lines:
        amplitude = np.abs(planes @ (weights * np.exp(-2j * np.pi * frequency_hz * meas.t))) / n
        if np.any(amplitude > SHOWN_SIGMAS * scatter):
            out.append((label, float(amplitude.max())))
    return out


def changed_lines(problem: Problem, before, after) -> list[tuple[str, float, float]]:
    """(label, frequency Hz, amplitude m) of the lines that change most between two models'
    lines, largest first, one per label: the change of the line's full-spectrum amplitude
    in either plane."""
    f_rot, f_slip = frequencies(problem.meas)
    frequency_hz, Yb = before
    _, Yc = after
    dY = Yc - Yb
    z = np.abs(np.column_stack([dY[:, 0] + 1j * dY[:, 1], dY[:, 2] + 1j * dY[:, 3]])).max(axis=1)
    order = np.argsort(-z)
    lines = []
    for i in order[:MAX_LINES]:
        fr = frequency_hz[i]
        if z[i] < LINE_SHARE * z[order[0]] or z[i] < LINE_MIN_M:
            break
        label = analysis.label_frequency(fr, f_rot, f_slip, 0.01) or f"{fr:.3f} Hz"
        if label not in [line[0] for line in lines]:
            lines.append((label, float(fr), z[i]))
    return lines


def describe_changes(effect: str, lines: list[tuple[str, float]], f_rot: float, f_slip: float) -> str:
    """The lines the effect changes that the residual shows (label, amplitude there m), in
    a vibration engineer's words: the pull's beat, a backward line, lines locked to the
    keyphasor."""
    said = lines[:SAID_LINES]
    parts = [f"{label} ({amp * 1e6:.2f} um)" for label, amp in said]
    beat = any(l.startswith(("f + f_slip", "-(f + f_slip)")) for l, _ in said)
    s = "the residual shows lines at " + ", ".join(parts) if parts else "the residual shows nothing it changes"
    if beat:
        s = f"a line at f + f_slip ({f_rot + f_slip:.3f} Hz) and a beat at f_slip ({f_slip:.4f} Hz); " + s
    if any(l.startswith("-1X") for l, _ in said) and not beat:
        s = "a backward -1X line (elliptic orbits, x and y 1X unequal); " + s
    if any(l in ("2X", "3X", "-2X", "-3X") for l, _ in said) and effect == "runout":
        s = "lines at 2X and 3X locked to the keyphasor; " + s
    return s


# what else explains the record -----------------------------------------------------------
BALANCE, PROBE_TRACK = "unbalance", "runout"


def alternatives(problem: Problem, verdict: list[str], chosen: dict[str, dict], sse: float, shift,
                 first_round=()) -> list[str]:
    """Notes on a verdict that another effect explains equally well.

    At one speed a change of the 1X response alone is as well a change of the balance
    state as a 1X runout of the probe tracks: in an isotropic machine both add the same
    forward 1X line at each plane. The verdict names the unbalance (the least-known
    number of any machine); when runout in its place, with the rest of the verdict
    refitted, leaves an error the unbalance does not significantly beat, the note says so
    and what would tell them apart. ``chosen``: the verdict's fitted parameters (and the
    model's refits); ``sse``: the squared error of the model with them, ``shift`` its
    alignment; ``first_round``:
    the candidates fitted on top of the model alone (a runout among them is the rival of
    a verdict that is the unbalance alone)."""
    if BALANCE not in verdict or PROBE_TRACK in verdict or PROBE_TRACK in problem.base:
        return []
    fitted_alone = [c.fit for c in first_round if c.effect == PROBE_TRACK]
    if verdict == [BALANCE] and fitted_alone:
        rival = fitted_alone[0]
    else:
        rival = fit_candidate(problem, PROBE_TRACK, {e: p for e, p in chosen.items() if e != BALANCE})
    evaluator = problem.evaluator(rival.names)
    n_balance = len([k for k, p in lookup(BALANCE).params.items() if p.fit])
    beaten = problem.change(Held.of(rival), problem.held(chosen, shift))
    if judge(beaten, n_balance, problem.noise_seen_by(evaluator).n_samples).significant:
        return []
    if not problem.covers_record(evaluator):     # fitted on a stretch: compared on the same stretch
        sse = float(np.sum(evaluator.sse(problem.machine_with(chosen), problem.names_with(chosen))))
    power = evaluator.measured_power
    where, separate = speeds_held(problem)
    return [f"1X runout of the probe tracks explains the record equally (NRMSE {math.sqrt(max(rival.sse, 0) / power):.4f}"
            f" with runout in place of unbalance, {math.sqrt(max(sse, 0) / power):.4f} with it): {where} a change "
            "of the 1X response cannot be told from 1X runout. The verdict names the unbalance, the least-known "
            f"number of any machine. {separate} (the unbalance response follows the speed squared through the "
            "bearings' response, runout stays the same), and so would a slow-roll record (runout reads at a few "
            "hundred rpm, unbalance does not). At one speed it can also be an error of the machine file's rotor, "
            "bearing or controller data, which changes the 1X response as a balance state does"]


def speeds_held(problem) -> tuple[str, str]:
    """(where the records were taken, what would add a speed), in words: one speed (every
    record steady within 2% of one), or the speeds the records span."""
    records = [part.meas for part in problem.parts]
    lo = min(float(np.min(m["speed_rpm"])) for m in records)
    hi = max(float(np.max(m["speed_rpm"])) for m in records)
    if all(is_steady(m) for m in records) and hi - lo <= ONE_SPEED * hi:
        mean = float(np.mean(np.concatenate([m["speed_rpm"] for m in records])))
        return f"at one speed ({mean:.0f} rpm)", "A second speed would separate the two"
    what = "this record's" if len(records) == 1 else "these records'"
    return f"over {what} speeds ({lo:.0f}-{hi:.0f} rpm)", "A wider speed range would separate the two"


#: records whose speeds lie within this share of each other are at one speed
ONE_SPEED = 0.02


# what the final model leaves ------------------------------------------------------------
#: the classes of an unexplained line, and what each says
LINE_CLASSES = {
    "order": "an order of the speed (k f, k whole or a simple fraction): it follows the speed across the records "
             "or along the ramp, or falls on an order at the one speed there is",
    "sideband": "a slip sideband (k f +- f_slip) or the motor's field frequency f + f_slip and its multiples",
    "fixed": "a frequency that stays put while the speed changes: structure, the electrical supply, a mode",
    "whirl": "a subsynchronous whirl, forward or backward, that is not an order of the speed",
    "not_order": "at one speed (or followed without telling): no order of it and no slip sideband; a second "
                 "speed would tell what it is",
}

#: an unexplained line stands this many times above the noise's level of a line where it lies:
#: a complex Gaussian's amplitude passes it with p = e^-64 per bin (the local level, so a line
#: that grows more certain with the record's length is listed however small)
LINE_SIGMAS = 8.0
#: and this many times the model's own error there (its relative error, twin.analysis.likelihood,
#: times the model's amplitude at that frequency): a line the model predicts is not unexplained
#: while the residual there stays within the model's budget
BUDGET_SIGMAS = 5.0
SPREAD_BINS = 4096     # bins about a peak its model budget is read over (the wander's spread within)
LINE_PRESENT = 4.0     # a line shows at a frequency where its amplitude is this many times the noise's there
LINE_RATIO = 1.5       # one reading (fixed, or following the speed) beats the other by this ratio of amplitudes,
LINE_EVIDENCE = 25.0   # and by this many times the noise's power (a likelihood ratio of e^12)
TRACKS_APART = 0.8     # along a record, a fixed and an order track more alike than this are not told apart
APART = 3.0            # the readings are told apart where they lie this many 1/T apart (the Hann main lobe is 2/T)
WHIRL_RATIO = 2.0      # forward (backward) when that part is this many times the other: an orbit at least 1:3 round
MAINS_HZ = (50.0, 60.0)
SIDELOBES = (6.0, 0.05)   # the Hann window's sidelobes: within 6/T of a line, under 5% of it (the first is 2.7%)
SIDEBAND_ORDERS = 3    # the slip sidebands and field multiples looked for: of 1X, 2X, 3X (the pull's, PHYSICS.md)
SIMPLE_FRACTIONS = ((1, 3), (1, 2), (2, 3))    # the subsynchronous fractions of the speed named as orders


@dataclass(frozen=True)
class UnexplainedLine:
    """A residual line above the noise, read physically: its class (LINE_CLASSES), what
    it means and what to look for, how it whirls, and the order of the speed it is."""
    frequency_hz: float
    amplitude_m: float
    channels: tuple[str, ...]     # where it shows, largest first
    label: str | None             # the machine frequency it falls on, if any
    record: str | None = None     # the record it shows in, when several were diagnosed together
    kind: str | None = None       # its class, a key of LINE_CLASSES
    meaning: str = ""             # what it is and what to look for, in words
    direction: str | None = None  # "forward", "backward" (whirls; the full spectrum) or "linear" (along one direction)
    order: str | None = None      # the order of the speed it is ("2X", "1/2X", "0.43X"), when it is one

    def to_dict(self) -> dict:
        out = {"frequency_hz": self.frequency_hz, "amplitude_m": self.amplitude_m, "channels": list(self.channels)}
        out |= ({"label": self.label} if self.label else {}) | ({"record": self.record} if self.record else {})
        if self.kind:
            out |= {"class": self.kind, "meaning": self.meaning, "direction": self.direction}
        return out | ({"order": self.order} if self.order else {})

    def format(self) -> str:
        return (f"{self.frequency_hz:.3f} Hz {self.amplitude_m * 1e6:.2f} um ({','.join(self.channels)})"
                + (f" [{self.label}]" if self.label else "") + (f" in {self.record}" if self.record else "")
                + (f": {self.kind}, {self.meaning}" if self.kind else ""))


def unexplained_in(parts, model_signals, n: int = 8, joint: bool = False, fitted=()) -> list[UnexplainedLine]:
    """The unexplained lines of each record (``parts``: their problems; ``model_signals``:
    the final model's signals in each), each followed into the other records: a line at
    f in a record at speed f_r is at f (fixed) or at (f / f_r) times the speed (an order)
    in a record at another speed. ``fitted``: the effects the diagnosis fitted (a line is
    never read as one of them)."""
    spectra = [LineSpectra(p, s, p.meas.meta.get("source") if joint else None, fitted)
               for p, s in zip(parts, model_signals)]
    return [line for s in spectra for line in s.lines(n, [o for o in spectra if o is not s])]


class DemeanedChannels:
    """The channels of signals (4, N), each de-meaned over the kept samples when it is read:
    one channel's copy at a time, not the whole (4, N)."""

    def __init__(self, signals: np.ndarray, mask=None):
        self.signals, self.mask = signals, mask

    def __len__(self) -> int:
        return len(self.signals)

    def __getitem__(self, c: int) -> np.ndarray:
        return analysis.demeaned(self.signals[c], self.mask)

    def __iter__(self):
        return (self[c] for c in range(len(self)))


class Spectrum:
    """Amplitude spectra of a residual (4, N) sampled at equal steps ``d`` (s, or
    revolutions), Hann window ``w``, padded to n_fft: per channel (A, one-sided, m) and
    of both planes' x + j y together (``whirl``, both signs in numpy's order: forward whirl
    at positive, backward at negative frequency; the root sum of squares of the two
    planes' amplitudes), with the noise's level of a line at one frequency: the record's
    local level there (``local``, twin.analysis.local_noise, on a spectrum in Hz) or one
    level per channel (``noise_rms``, m). Each a channel or a plane at a time
    (analysis.padded_amplitude): a 10-minute record's are 2^23 bins, held in float32 (a
    line's amplitude to 1e-7 of itself)."""

    def __init__(self, r: np.ndarray, w: np.ndarray, d: float, n_fft: int, noise_rms: np.ndarray,
                 local: LocalNoise | None = None, model: np.ndarray | None = None, budget=None):
        self.step = 1.0 / (n_fft * d)
        self.resolution = 1.0 / (r.shape[1] * d)      # 1/T (Hz), or one cycle over the record's revolutions
        self.axis = np.fft.rfftfreq(n_fft, d)
        self.A = np.empty((len(r), n_fft // 2 + 1), np.float32)
        for c, channel in enumerate(r):
            analysis.padded_amplitude(channel, w, n_fft, one_sided=True, out=self.A[c])
        self.A *= 2
        self.whirl = analysis.padded_amplitude(r[0] + 1j * r[1], w, n_fft, out=np.empty(n_fft, np.float32))
        np.hypot(self.whirl, analysis.padded_amplitude(r[2] + 1j * r[3], w, n_fft, out=np.empty(n_fft, np.float32)),
                 out=self.whirl)
        self.gain = 2 * np.sqrt(np.sum(w ** 2)) / np.sum(w)     # a line's amplitude per unit noise RMS
        self.local = local
        #: the model's own amplitude spectrum (float32) and its error budget (x, amplitudes ->
        #: m): a residual line within BUDGET_SIGMAS of the model's error there is the model's
        self.model_A, self.budget = None, budget
        if model is not None and budget is not None:
            self.model_A = np.empty((len(model), n_fft // 2 + 1), np.float32)
            for c, channel in enumerate(model):
                analysis.padded_amplitude(channel, w, n_fft, one_sided=True, out=self.model_A[c])
            self.model_A *= 2
        self.noise_line = self.gain * (noise_rms if local is None else np.sqrt(np.min(local.level, axis=-1)))

    def model_error_at(self, c: int, bins: np.ndarray) -> np.ndarray:
        """The model's error budget (m) of channel c at the given bins: the budget of the
        model's spectrum on the bins about them (a running reach of the budget's spread)."""
        lo, hi = max(int(bins.min()) - SPREAD_BINS, 0), min(int(bins.max()) + SPREAD_BINS + 1, len(self.axis))
        window = self.budget(self.axis[lo:hi], self.model_A[c:c + 1, lo:hi].astype(float))[0]
        return window[bins - lo]

    def noise_line_at(self, x) -> np.ndarray:
        """The noise's level of a line at each of ``x`` (4, len), m: one frequency's share of
        the local noise there, or of the channel's level."""
        x = np.atleast_1d(np.asarray(x, float))
        if self.local is None:
            return np.repeat(self.noise_line[:, None], len(x), axis=1)
        return self.gain * np.sqrt(self.local.variance_at(x))

    def peaks(self, n: int) -> list[tuple[float, float, list[str]]]:
        """(where, amplitude m, channels largest first) of the largest lines above
        LINE_SIGMAS times the noise's level of a line where each lies, n per channel, merged
        across channels within 8 bins; a peak that could be a sidelobe of the window on a
        larger line is no line (SIDELOBES)."""
        found = []
        for c in range(4):
            a = self.A[c]
            pk = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > LINE_SIGMAS * self.noise_line[c]))[0] + 1
            pk = pk[a[pk] > LINE_SIGMAS * self.noise_line_at(self.axis[pk])[c]]
            if self.model_A is not None and len(pk):
                pk = pk[a[pk] > BUDGET_SIGMAS * self.model_error_at(c, pk)]
            for i in pk[np.argsort(-a[pk])][:n]:
                found.append((float(self.axis[i]), float(a[i]), CHANNELS[c]))
        merged: list[tuple[float, float, list[str]]] = []
        for fr, amp, ch in sorted(found, key=lambda x: -x[1]):
            for f0, _, channels in merged:
                if abs(f0 - fr) < 8 * self.step:
                    if ch not in channels:
                        channels.append(ch)
                    break
            else:
                merged.append((fr, amp, [ch]))
        return [(fr, amp, ch) for fr, amp, ch in merged
                if not any(abs(fr - f0) < SIDELOBES[0] * self.resolution and amp < SIDELOBES[1] * a0
                           for f0, a0, _ in merged)]

    def z(self, lo: float, hi: float) -> float:
        """The largest amplitude in [lo, hi], any channel, in units of the noise's there."""
        i0 = max(int(np.floor(max(lo, 0.0) / self.step)), 0)
        i1 = min(int(np.ceil(max(hi, 0.0) / self.step)), len(self.axis) - 1)
        if i1 < i0:
            return 0.0
        return float(np.max(self.A[:, i0:i1 + 1] / self.noise_line_at(0.5 * (self.axis[i0] + self.axis[i1]))))

    def direction(self, x: float) -> str:
        """How the line at ``x`` whirls: forward or backward when that part of the full
        spectrum (both planes) is WHIRL_RATIO times the other, linear otherwise."""
        i = int(round(x / self.step))
        fwd, bwd = self.whirl[i], self.whirl[-i]
        return "forward" if fwd >= WHIRL_RATIO * bwd else "backward" if bwd >= WHIRL_RATIO * fwd else "linear"


Track = tuple[np.ndarray, np.ndarray]     # a track's conjugate phasor (N,) and its projections of the channels (4,)


class Tracks:
    """Lines along a ramp fitted as tracks: at a fixed frequency (e^{j 2 pi f t}) or at an
    order of the speed (e^{j q theta}), two at a time by least squares weighted by the
    Hann window, so that a line of one kind is told from the smear of one of the other
    kind that crosses it."""

    def __init__(self, t: np.ndarray, theta: np.ndarray, w: np.ndarray, r: np.ndarray, noise_rms: np.ndarray):
        self.t, self.theta, self.w, self.w2, self.noise_rms = t, theta, w, w ** 2, noise_rms
        self.wr = (w * r).T                     # (N, 4)
        self.sum_w, self.sum_w2 = float(np.sum(w)), float(np.sum(w ** 2))
        self.cache: dict[tuple[str, float], Track] = {}

    def fixed(self, f: float) -> Track:
        return self.track(("f", f), lambda: np.exp(-2j * np.pi * f * self.t))

    def order(self, q: float) -> Track:
        return self.track(("q", q), lambda: np.exp(-1j * q * self.theta))

    def track(self, key, phasor) -> Track:
        if key not in self.cache:
            e = phasor()
            self.cache[key] = (e, e @ self.wr)
        return self.cache[key]

    def overlap(self, one: Track, two: Track) -> float:
        """How alike two tracks are over the record: |sum w e_1 conj(e_2)| / sum w (1: the same)."""
        return abs(complex(np.dot(self.w, one[0] * two[0].conj()))) / self.sum_w

    def fit(self, tracks: list[Track]) -> tuple[np.ndarray, np.ndarray]:
        """The tracks fitted together to the residual: for each, (its amplitude in units of
        its standard error, the largest over the channels; its amplitude so fitted over its
        amplitude fitted alone, in the channel where it is largest alone)."""
        E = np.vstack([e for e, _ in tracks])
        G, H = (E * self.w) @ E.conj().T, (E * self.w2) @ E.conj().T    # G_kl = sum w e_k conj(e_l), and with w^2
        y = np.vstack([projection for _, projection in tracks])              # (K, 4)
        Gi = np.linalg.pinv(G)
        a = Gi @ y
        var = np.real(np.diag(Gi @ H @ Gi.conj().T))        # per unit noise variance
        z = np.abs(a) / (np.sqrt(np.maximum(var, 1e-300))[:, None] * self.noise_rms[None, :])
        alone = np.abs(y) / self.sum_w
        c = np.argmax(alone, axis=1)
        k = np.arange(len(tracks))
        return z.max(axis=1), np.abs(a[k, c]) / np.maximum(alone[k, c], 1e-300)


@dataclass(frozen=True)
class Reading:
    """What following a line to other speeds found. ``verdict``: "follows" (the speed),
    "fixed", "both" (it shows both ways there), "absent" (neither way), "open" (along a
    ramp, as sharp either way), or None (no other speed to follow it to); ``speeds``: the
    speeds it was followed over, in words ("at 2450 rpm and 1600 rpm", "along the ramp
    (1900-2400 rpm)"); ``track``: where an order of the speed lies at them."""
    verdict: str | None
    speeds: str = ""
    track: str = ""


class LineSpectra:
    """One record's residual read for lines: in frequency, and on a ramp also in orders of
    the speed (the residual resampled at equal steps of the rotor angle, where a line that
    follows the speed is as sharp as a fixed one is in frequency)."""

    def __init__(self, problem: Problem, model_signals: np.ndarray, record: str | None = None, fitted=()):
        meas = self.meas = problem.meas
        self.record = record
        self.fitted = frozenset(fitted)
        r = analysis.record_residual(meas, model_signals)
        N = r.shape[1]
        n_fft = int(2 ** np.ceil(np.log2(N * 2)))
        w = np.hanning(N)
        model = DemeanedChannels(model_signals, meas.mask)
        self.freq = Spectrum(r, w, 1.0 / meas.fs, n_fft, problem.noise_rms, problem.local_noise, model,
                             problem.model_error.budget)
        self.T = N / meas.fs
        self.tol = 0.5 / self.T                   # a line's frequency is known within this, Hz
        self.f_rot, self.f_slip = frequencies(meas)
        self.f_rot = self.f_rot or 1e-9          # a rotor at rest: no order to read a line against (read_line)
        self.f_lo, self.f_hi = (float(v) / 60 for v in np.percentile(meas["speed_rpm"], [0.5, 99.5]))
        self.orders, self.revs = None, self.f_rot * self.T
        self.steady = is_steady(meas)
        tenth = max(len(meas.t) // 10, 1)
        sp = meas["speed_rpm"] / 60
        self.ramp = abs(float(np.mean(sp[-tenth:]) - np.mean(sp[:tenth]))) >= 0.5 * (self.f_hi - self.f_lo) > 0
        theta = meas["theta"]
        if not self.steady and theta[-1] > theta[0] and np.all(np.diff(theta) >= 0):
            grid = np.linspace(theta[0], theta[-1], N)
            resampled = np.array([np.interp(grid, theta, channel) for channel in r])
            self.revs = float(theta[-1] - theta[0]) / (2 * np.pi)
            model_resampled = np.array([np.interp(grid, theta, channel) for channel in model])
            self.orders = Spectrum(resampled, np.interp(grid, theta, w), self.revs / (N - 1), n_fft,
                                   problem.noise_rms, model=model_resampled,
                                   budget=lambda q, a, f_rot=self.f_rot: problem.model_error.budget(q * f_rot, a))
            self.track = Tracks(meas.t, theta, w, r, problem.noise_rms)

    @property
    def here(self) -> str:
        """The one speed a line is read at, when it cannot be followed, in words."""
        return (f"this speed ({60 * self.f_rot:.0f} rpm)" if self.steady
                else f"the record's mean speed ({60 * self.f_rot:.0f} rpm)")

    @property
    def speeds(self) -> str:
        """The record's speed, or the range its speed spans, in words."""
        lo, hi = 60 * self.f_lo, 60 * self.f_hi
        return f"{60 * self.f_rot:.0f} rpm" if hi - lo < ONE_SPEED * hi else f"{lo:.0f}-{hi:.0f} rpm"

    def lines(self, n: int, others: list["LineSpectra"]) -> list[UnexplainedLine]:
        """The record's n largest lines, each read: at one speed (or a speed the ramp does
        not change enough) at its frequency and followed into the ``others``; along a ramp
        by whether it is sharper at a fixed frequency or in orders of the speed."""
        found = self.freq.peaks(n)
        if self.orders is None:
            return [self.line(f, a, ch, f / self.f_rot, self.freq, self.followed(f, others)) for f, a, ch in found[:n]]
        return self.along_ramp(found, self.orders.peaks(2 * n))[:n]

    def along_ramp(self, found: list, orders: list) -> list[UnexplainedLine]:
        """The lines of a ramp from its peaks in frequency (``found``) and in orders
        (``orders``), largest first: each, in turn, is the smear of a larger line of the
        other kind that crosses it, or a sidelobe's worth of a neighbour (absorbed, no
        line), or a line of its own: fixed, following the speed, or either ("open")."""
        peaks = sorted([(a, "fixed", x, ch) for x, a, ch in found] + [(a, "follows", x, ch) for x, a, ch in orders],
                       key=lambda p: -p[0])
        kept: list[tuple[str, float]] = []      # (reading, frequency Hz or order) of the lines so far
        out = []
        for a, kind, x, ch in peaks:
            if kind == "follows":
                x = (simple_value(x, self.tol_q) or ("", x))[1]      # at the simple order it falls on, if any
            f, q = (x, x / self.f_rot) if kind == "fixed" else (x * self.f_rot, x)
            rivals = [self.track.fixed(x1) if k == "fixed" else self.track.order(x1)
                      for k, x1 in kept if self.near(k, x1, kind, f, q)]
            own, other = (self.track.fixed(f), self.track.order(q)) if kind == "fixed" else \
                (self.track.order(q), self.track.fixed(f))
            verdict = self.ramp_verdict(own, other, rivals, kind, "follows" if kind == "fixed" else "fixed")
            if verdict == "absorbed":
                continue
            reading = verdict or "open"
            if reading != "open" and reading != kind:      # the other kind's smear of a line not among its peaks
                x = q if reading == "follows" else f
                if any(k == reading and abs(x1 - x) < 8 * (self.orders if k == "follows" else self.freq).step
                       for k, x1 in kept):
                    continue
            kind_now = kind if reading == "open" else reading
            kept.append((kind_now, q if kind_now == "follows" else f))
            spectrum = self.orders if kind_now == "follows" else self.freq
            out.append(self.line(f, a, ch, q, spectrum, self.along(reading, q if reading == "follows" else 0.0)))
        return sorted(out, key=lambda line: -line.amplitude_m)

    def near(self, kind: str, x: float, other_kind: str, f: float, q: float) -> bool:
        """Whether a line (``kind`` "fixed" at x Hz, or "follows" at the order x) can lend
        its smear to a line read ``other_kind`` at f Hz, q times the mean speed: a line of
        the other kind that crosses it, or one of its own kind a few sidelobes from it."""
        if kind == other_kind:
            spectrum = self.freq if kind == "fixed" else self.orders
            return abs(x - (f if kind == "fixed" else q)) < SIDELOBES[0] * spectrum.resolution
        return self.passes(x, f) if kind == "follows" else self.passes(q, x)

    def passes(self, q: float, f: float) -> bool:
        """Whether the order q passes within a main lobe of the frequency f along the ramp."""
        lobe = 2 / self.T + self.tol
        return q * self.f_lo - lobe <= f <= q * self.f_hi + lobe

    def ramp_verdict(self, own: Track, other: Track, rivals: list[Track], this: str, that: str) -> str | None:
        """A line read along the ramp (``own``: its track as read, fixed or an order):
        "absorbed" when the lines that cross it or lie a few sidelobes from it
        (``rivals``), fitted with it, explain half of it or more; else which of its own
        reading (``this``) and the other (``that``; ``other``: the other kind's track
        through it at the mean speed) holds, the two fitted together; None when neither."""
        if rivals:
            z, kept = self.track.fit([own, *rivals])
            if z[0] < LINE_PRESENT or kept[0] < 0.5:
                return "absorbed"
        if self.track.overlap(own, other) > TRACKS_APART:
            return None           # the speed changes too little along the record to tell the two readings apart
        z_own, z_other = self.track.fit([own, other])[0]
        return judged(float(z_own), float(z_other), this, that)

    @property
    def tol_q(self) -> float:
        """An order's precision: half a cycle over the record."""
        return 0.5 / self.revs

    def along(self, verdict: str | None, q: float = 0.0) -> Reading:
        """The reading of a line along this ramp; ``q``: its order, when it follows the speed."""
        along = "along the ramp" if self.ramp else "along the record"
        return Reading(verdict or "open", f"{along} ({self.speeds})",
                       f"{q * self.f_lo:.1f}-{q * self.f_hi:.1f} Hz at {self.speeds} {along}")

    def followed(self, f: float, others: list["LineSpectra"]) -> Reading:
        """A line at f here, at speed f_rot, followed into the records at other speeds: at
        f there (fixed) or at q = f / f_rot times their speed (an order), each as far as
        the two lie apart there."""
        q, q_tol = f / self.f_rot, self.tol / abs(self.f_rot)
        fixed, follows, speeds, track = [], [], [self.speeds], [f"{f:.2f} Hz at {self.speeds}"]
        for o in others:
            band_f = self.tol + o.tol
            if o.orders is None:
                band_q = q_tol * o.f_rot + o.tol
                gap = abs(q * o.f_rot - f)
            else:
                band_q = (q_tol + o.tol_q) * o.f_hi
                gap = 0.0 if q * o.f_lo <= f <= q * o.f_hi else min(abs(q * o.f_lo - f), abs(q * o.f_hi - f))
            if gap < APART / o.T + band_f + band_q:
                continue                      # at about this speed: it reads the same either way
            fixed.append(o.freq.z(f - band_f, f + band_f))
            if o.orders is None:
                follows.append(o.freq.z(q * o.f_rot - band_q, q * o.f_rot + band_q))
                track.append(f"{q * o.f_rot:.2f} Hz at {o.speeds}")
            else:
                follows.append(o.orders.z(q - q_tol - o.tol_q, q + q_tol + o.tol_q))
                track.append(f"{q * o.f_lo:.1f}-{q * o.f_hi:.1f} Hz at {o.speeds}")
            speeds.append(o.speeds)
        if not fixed:
            return Reading(None)
        z_fixed, z_follows = float(np.linalg.norm(fixed)), float(np.linalg.norm(follows))
        verdict = judged(z_fixed, z_follows, "fixed", "follows")
        if verdict is None:
            verdict = "absent" if max(z_fixed, z_follows) < LINE_PRESENT else "both"
        return Reading(verdict, "at " + " and ".join(speeds), ", ".join(track))

    def line(self, f: float, amplitude: float, channels: list[str], q: float, spectrum: Spectrum,
             reading: Reading) -> UnexplainedLine:
        resolution = 8 * self.freq.step
        direction = spectrum.direction(q if spectrum is self.orders else f)
        kind, meaning, order = read_line(self, f, q, tuple(channels), direction, reading)
        return UnexplainedLine(f, amplitude, tuple(channels),
                               analysis.label_frequency(f, self.f_rot, self.f_slip, resolution), self.record,
                               kind, meaning, direction, order)

    def sideband(self, f: float) -> tuple[int, int] | None:
        """(k, m) when f is k f_rot + m f_slip, k up to SIDEBAND_ORDERS, with m = +-1, +-2
        or k (the field frequency's multiples), resolved from the orders (at least a main
        lobe, 2/T, away) and off them."""
        if self.orders is not None or abs(self.f_slip) < 2 / self.T:
            return None
        if simple_order(f / self.f_rot, self.tol / abs(self.f_rot)):
            return None
        for k in range(SIDEBAND_ORDERS + 1):
            for m in sorted({-2, -1, 1, 2, k} - {0}, key=abs):
                if abs(f - (k * self.f_rot + m * self.f_slip)) <= self.tol:
                    return k, m
        return None


def judged(z_a: float, z_b: float, a: str, b: str) -> str | None:
    """Which of two readings of a line (their amplitudes in units of the noise) holds: the
    one that shows, LINE_RATIO times the other and LINE_EVIDENCE noise powers above it."""
    if z_a >= LINE_PRESENT and z_a >= LINE_RATIO * z_b and z_a ** 2 - z_b ** 2 >= LINE_EVIDENCE:
        return a
    if z_b >= LINE_PRESENT and z_b >= LINE_RATIO * z_a and z_b ** 2 - z_a ** 2 >= LINE_EVIDENCE:
        return b
    return None


def simple_order(q: float, tol: float) -> str | None:
    """The order's name when q is a whole number (1X, 2X ...) or, below 1X, a simple
    fraction (1/3X, 1/2X, 2/3X) or, above it, a half order (3/2X, 5/2X ...), within tol."""
    named = simple_value(q, tol)
    return None if named is None else named[0]


def simple_value(q: float, tol: float) -> tuple[str, float] | None:
    """(name, exact value) of the simple order within tol of q (simple_order), or None."""
    k = round(q)
    if k >= 1 and abs(q - k) <= tol:
        return f"{k}X", float(k)
    for a, b in SIMPLE_FRACTIONS:
        if abs(q - a / b) <= tol:
            return f"{a}/{b}X", a / b
    h = round(2 * q)
    if q > 1 and h % 2 and abs(q - h / 2) <= tol:
        return f"{h}/2X", h / 2
    return None


def mains(f: float, tol: float) -> str | None:
    """'2 x 50 Hz' when f is a multiple (up to the 10th) of a mains frequency, within tol."""
    for base in MAINS_HZ:
        k = round(f / base)
        if 1 <= k <= 10 and abs(f - k * base) <= tol:
            return f"{base:.0f} Hz" if k == 1 else f"{k} x {base:.0f} Hz"
    return None


def read_line(spec: LineSpectra, f: float, q: float, channels: tuple[str, ...], direction: str,
              reading: Reading) -> tuple[str, str, str | None]:
    """(class, meaning, order) of a line at f (q times the record's mean speed) that whirls
    ``direction``, as followed to other speeds (``reading``)."""
    where = "on all four probes" if len(channels) == 4 else f"on {', '.join(channels)}" + (
        " only" if len(channels) == 1 else "")
    whirls = {"forward": "a forward whirl", "backward": "a backward whirl",
              "linear": "along one direction (not a whirl)"}[direction]
    if abs(spec.f_rot) * spec.T < 1:
        return "not_order", (f"{f:.2f} Hz, {whirls}, {where}: the rotor turns less than once in the record, so "
                             "there is no order of the speed to read it against"), None
    along_ramp = spec.orders is not None and reading.verdict == "follows"
    q_tol = spec.tol_q if along_ramp else spec.tol / abs(spec.f_rot)
    named = simple_order(q, q_tol)
    below = direction != "linear" and q < 1 - q_tol     # a subsynchronous whirl
    band = spec.sideband(f) if reading.verdict != "fixed" else None     # a sideband moves with the speed
    if band is not None:
        return "sideband", sideband_meaning(spec, f, *band, whirls, where), None
    if reading.verdict == "follows":
        if named is None and below:
            return "whirl", (f"{whirls} at {q:.2f}X, {where}, following the speed ({reading.track}): a whirl "
                             "locked to a fraction of the speed that is no simple one (a fluid whirl: a seal, the "
                             "gas in the gap), not a natural frequency"), f"{q:.2f}X"
        order = named or f"{q:.2f}X"
        return "order", (f"{order}, {whirls}, {where}, following the speed ({reading.track}): "
                         f"{order_hint(named, direction, spec.fitted)}"), order
    if reading.verdict == "fixed":
        if below:
            return "whirl", (f"{whirls} at a fixed {f:.2f} Hz ({q:.2f}X here), {where}, at the same frequency "
                             f"{reading.speeds}: a self-excited whirl at a natural frequency of the rotor on its "
                             "bearings, not the unbalance: " + ("an instability (cross-coupling, too little phase "
                                                                "margin in the control)" if direction == "forward"
                                                                else "a rub's dry-friction whip on the backup "
                                                                     "bearings, or a mode the control excites")), None
        return "fixed", fixed_meaning(f, spec.tol, whirls, where, direction, reading.speeds), None
    at = f"{f:.2f} Hz ({q:.2f}X at {60 * spec.f_rot:.0f} rpm)"
    followed = {"both": f"; followed {reading.speeds}, it shows both at {f:.2f} Hz and at {q:.2f}X, so which "
                        "it is stays open",
                "absent": f"; followed {reading.speeds}, it shows in no other record",
                "open": f"; {reading.speeds} the speed changes too little to tell whether it stays put or follows "
                        "the speed"}.get(reading.verdict, "")
    if named is not None:
        return "order", (f"{named} at {spec.here}, {whirls}, {where}: {order_hint(named, direction, spec.fitted)}"
                         f", if it follows the speed; a record at a second speed would confirm it{followed}"), named
    if below:
        return "whirl", (f"{whirls} at {at}, {where}: not an order of the speed at {spec.here}. A self-excited whirl "
                         "at a natural frequency (an instability, a rub's whip) stays at its frequency at another "
                         "speed, a fluid whirl follows the speed: a record at a second speed would tell"
                         f"{followed}"), None
    supply = mains(f, spec.tol)
    return "not_order", (f"{at}, {whirls}, {where}: not an order of the speed at {spec.here}, nor a slip sideband"
                         + (f"; on the mains frequency ({supply}): electrical pickup is likely" if supply else "")
                         + "; a record at a second speed would tell a fixed source (structure, electrical supply) "
                           f"from one that follows the speed{followed}"), None


def order_hint(named: str | None, direction: str, fitted=frozenset()) -> str:
    """What an order of the speed points at; ``fitted``: the effects already fitted, which
    a line the final model leaves is not."""
    if named == "1X":
        if direction == "backward" and "anisotropy" not in fitted:
            return "elliptic orbits: the bearings' axes unequally stiff (anisotropy)"
        if direction != "backward" and not {"unbalance", "runout"} <= fitted:
            return "the balance state or 1X runout of the probe tracks"
        return ("the rotor's 1X response differs from the model's beyond the fitted effects "
                f"({', '.join(sorted(fitted & {'unbalance', 'runout', 'anisotropy'}))}): a stiffness, damping or "
                "cross-coupling the machine file lacks")
    if named is None:
        return "locked to the speed at a ratio that is no simple one: a rolling element (the backup bearings), a drive"
    if named.endswith("/2X") or named.endswith("/3X"):
        return "a fraction of the speed: a rub (the backup bearings, a seal) or looseness"
    return "locked to the rotation: runout of the probe tracks at this order, a coupling's misalignment, looseness"


def sideband_meaning(spec: LineSpectra, f: float, k: int, m: int, whirls: str, where: str) -> str:
    slip = "f_slip" if abs(m) == 1 else f"{abs(m)} f_slip"
    at = f"({f:.3f} Hz; f = {spec.f_rot:.3f} Hz, f_slip = {spec.f_slip:.3f} Hz)"
    if k == 0:
        return f"the slip frequency {slip} itself {at}, {whirls}, {where}: the beat of the motor's pull"
    if m == k:
        what = "the field frequency f + f_slip" if k == 1 else f"{k} x the field frequency f + f_slip"
        return (f"{what} {at}, {whirls}, {where}: the motor's field turning"
                + (": its pull (ump), which the model lacks or holds wrong" if k == 1
                   else ": a harmonic of its supply (the drive's output), or the pull's harmonics"))
    return (f"{k}X {'+' if m > 0 else '-'} {slip} {at}, {whirls}, {where}: a slip sideband, the motor's pull "
            "modulating the response at the slip frequency")


def fixed_meaning(f: float, tol: float, whirls: str, where: str, direction: str, speeds: str) -> str:
    supply = mains(f, tol)
    head = f"a fixed {f:.2f} Hz line, {whirls}, {where}, at the same frequency {speeds}"
    if supply:
        return (f"{head}: on the mains frequency ({supply}): electrical (pickup on the probe wiring or in the "
                "amplifiers, a transformer's hum), not the rotor")
    if direction != "linear":
        return (f"{head}: the rotor at a natural frequency of its own (a mode on its bearings) driven by something "
                "other than the speed: the structure, the control, the supply")
    return f"{head}: a structural or electrical source (a housing or foundation mode, the supply), not the rotor"
