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
from twin.analysis.diagnosis.problem import Problem
from twin.analysis.evaluate import is_steady
from twin.analysis.signals import CHANNELS
from twin.effects import lookup

MAX_LINES = 6        # lines compared for the evidence, at most,
LINE_SHARE = 0.1     # each at least this share of the largest change,
LINE_MIN_M = 1e-9    # and above this, m
SAID_LINES = 3       # lines named in the evidence


def evidence(problem, base_extra: dict, fit: Fit) -> str:
    """The lines the effect changes most (against the model with ``base_extra``), in words:
    in the one record, or in the first of several whose residual shows them."""
    said = [record_evidence(part, base_extra, replace(fit, shift=shift))
            for part, shift in zip(problem.parts, problem.split(fit.names, fit.shift))]
    if len(said) == 1:
        return said[0][1]
    shown = [(part, text) for part, (lines, text) in zip(problem.parts, said) if lines]
    part, text = shown[0] if shown else (problem.parts[0], said[0][1])
    return f"in {part.meas.meta.get('source')} ({len(shown)} of {len(said)} records show it): {text}"


def record_evidence(problem: Problem, base_extra: dict, fit: Fit) -> tuple[list, str]:
    """(the lines the measured residual shows, the evidence in words) in one record."""
    cls = lookup(fit.effect)
    what = cls.signature or (cls.__doc__ or fit.effect).strip().splitlines()[0]
    evaluator = problem.evaluator(fit.names)
    evaluator.set_shift(fit.shift)
    before = evaluator.lines(problem.machine_with(base_extra), problem.names_with(base_extra))
    if before is None:      # a model known only in time
        return [], f"fitted by MuJoCo runs over {evaluator.meas.duration:.1f} s: {what}"
    after = evaluator.lines(problem.machine_with(fit.params), fit.names)
    residual = analysis.residual(evaluator.meas.displacements(),
                                 evaluator.signals(problem.machine_with(base_extra), problem.names_with(base_extra)),
                                 evaluator.meas.mask)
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


def alternatives(problem: Problem, verdict: list[str], chosen: dict[str, dict], sse: float,
                 first_round=()) -> list[str]:
    """Notes on a verdict that another effect explains equally well.

    At one speed a change of the 1X response alone is as well a change of the balance
    state as a 1X runout of the probe tracks: in an isotropic machine both add the same
    forward 1X line at each plane. The verdict names the unbalance (the least-known
    number of any machine); when runout in its place, with the rest of the verdict
    refitted, leaves an error the unbalance does not significantly beat, the note says so
    and what would tell them apart. ``chosen``: the verdict's fitted parameters (and the
    model's refits); ``sse``: the squared error of the model with them; ``first_round``:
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
    if not problem.covers_record(evaluator):     # fitted on a stretch: compared on the same stretch
        evaluator.set_shift(())
        sse = float(np.sum(evaluator.sse(problem.machine_with(chosen), problem.names_with(chosen))))
    n_balance = len([k for k, p in lookup(BALANCE).params.items() if p.fit])
    if judge(problem.noise_seen_by(evaluator), rival.sse, sse, n_balance).significant:
        return []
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
@dataclass(frozen=True)
class UnexplainedLine:
    """A residual line above the noise."""
    frequency_hz: float
    amplitude_m: float
    channels: tuple[str, ...]     # where it shows, largest first
    label: str | None             # the machine frequency it falls on, if any
    record: str | None = None     # the record it shows in, when several were diagnosed together

    def to_dict(self) -> dict:
        out = {"frequency_hz": self.frequency_hz, "amplitude_m": self.amplitude_m, "channels": list(self.channels)}
        return out | ({"label": self.label} if self.label else {}) | ({"record": self.record} if self.record else {})

    def format(self) -> str:
        return (f"{self.frequency_hz:.3f} Hz {self.amplitude_m * 1e6:.2f} um ({','.join(self.channels)})"
                + (f" [{self.label}]" if self.label else "") + (f" in {self.record}" if self.record else ""))


def unexplained_lines(problem: Problem, model_signals: np.ndarray, n: int = 8,
                      record: str | None = None) -> list[UnexplainedLine]:
    """Residual lines above the noise that the final model leaves in one record, per
    channel, merged across channels within a few bins (``record``: its name, said when
    several records were diagnosed together)."""
    meas = problem.meas
    r = analysis.residual(meas.displacements(), model_signals, meas.mask)
    fs = meas.fs
    N = r.shape[1]
    w = np.hanning(N)
    nfft = int(2 ** np.ceil(np.log2(N * 2)))
    f = np.fft.rfftfreq(nfft, 1 / fs)
    A = 2 * np.abs(np.fft.rfft(r * w, nfft, axis=1)) / np.sum(w)
    noise_rms = problem.noise_rms[:, None]
    noise_line = 2 * noise_rms * np.sqrt(np.sum(w ** 2)) / np.sum(w)
    threshold = np.maximum(8 * noise_line, 0.5 * noise_rms)
    f_rot, f_slip = frequencies(meas)
    found = []
    resolution = 2 * fs / nfft * 4
    for c in range(4):
        a = A[c]
        pk = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > threshold[c, 0]))[0] + 1
        for i in pk[np.argsort(-a[pk])][:n]:
            found.append((float(f[i]), float(a[i]), CHANNELS[c]))
    merged: list[tuple[float, float, list[str]]] = []
    for fr, amp, ch in sorted(found, key=lambda x: -x[1]):
        for f0, _, channels in merged:
            if abs(f0 - fr) < resolution:
                if ch not in channels:
                    channels.append(ch)
                break
        else:
            merged.append((fr, amp, [ch]))
    return [UnexplainedLine(fr, amp, tuple(channels), analysis.label_frequency(fr, f_rot, f_slip, resolution), record)
            for fr, amp, channels in merged[:n]]
