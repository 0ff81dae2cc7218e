"""The problem a diagnosis solves: one measurement (``Problem``) or several of one machine
(``JointProblem``), one base model, the noise statistics of each record, and the
candidate effects the records are long enough to hold.

Both give the fits the same interface: the evaluator of a model (for several records a
joint one, twin.analysis.joint_evaluator), the noise it is judged against, and the
records one by one (``parts``, each a single-record Problem, with ``split`` cutting a
model's alignment into theirs) for what is read per record: the evidence, the residual's
lines and whiteness."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from twin.analysis import signals as analysis
from twin.analysis.compare import frequencies, noise_floor
from twin.analysis.evaluate import Evaluators
from twin.analysis.evaluator import Evaluator
from twin.analysis.joint_evaluator import JointEvaluator
from twin.analysis.likelihood import Change, ModelError, RecordNoise, combined, spectral_change
from twin.analysis.local_noise import LocalNoise
from twin.analysis.ramp_evaluator import RampEvaluator, angle_term_bounds
from twin.core.catalogue import load_entry_points
from twin.core.errors import RecordTooShort
from twin.core.result import DISPLACEMENTS
from twin.effects import ALWAYS_ON, REGISTRY, Effect, lookup
from twin.effects.linear_terms import SHAFT_ORDERS

#: a time-domain fit on a steady record runs over this first stretch of it, s
TIME_DOMAIN_WINDOW_S = 2.0
#: the model's own floor, as a fraction of each channel's RMS: the twin's error against the
#: continuous law (the harmonic steady state agrees with MuJoCo and with an independent
#: plant to ~2e-5; the truncation of the pull's side lines and the hold of a digital
#: controller stay below ~1e-3), counted as noise in every gate so that a clean probe
#: gives no claim from the model's own error
MODEL_FLOOR = 1e-3
#: a white level under every test's local noise, as a share of each channel's RMS: the
#: digits the twin's agreement with MuJoCo and the independent plant holds (~2e-5), so
#: that clean probes leave a finite noise where a record has none
WHITE_FLOOR = 1e-4
#: the largest relative change of the steady lines with the relative speed, d ln Y /
#: d ln omega (3-8 on the reference machine, the most near the 2000 rpm critical speed):
#: a steady fit's lines at the mean speed miss a wandering record's by this times the
#: speed's relative departure (twin.analysis.harmonic_evaluator)
RESPONSE_SLOPE = 8.0


@dataclass(frozen=True)
class Held:
    """A model as fitted: the parameters of its added effects, the effects it runs, and
    its alignment (units of its evaluator's bounds)."""
    params: dict
    names: list
    shift: tuple

    @classmethod
    def of(cls, fit) -> "Held":
        """A fit (anything with ``params``, ``names`` and ``shift``) as the model it holds."""
        return cls(fit.params, fit.names, fit.shift)


@dataclass(frozen=True)
class NoiseStatistics:
    """The record's noise as the squared errors see it."""
    n_samples: int        # samples an error is summed over (the kept ones)
    noise_sse: float      # squared error a perfect model would leave, m^2
    noise_var: float      # noise variance per sample and channel, m^2

    @classmethod
    def of(cls, noise_rms: np.ndarray, n_samples: int) -> "NoiseStatistics":
        noise_sse = float(n_samples * np.sum(noise_rms ** 2))
        return cls(n_samples, noise_sse, noise_sse / (4 * n_samples))

    def over(self, n_samples: int) -> "NoiseStatistics":
        """The same noise over a stretch of ``n_samples``."""
        return NoiseStatistics(n_samples, self.noise_sse * n_samples / self.n_samples, self.noise_var)


#: the terms of the rotor angle's polynomial in time that the alignment's shifts (an angle
#: at mid-record, a drift of omega) take up
ALIGNED_TERMS = 2


def keyphasor_timing_s(meas, aligned: int = ALIGNED_TERMS) -> float:
    """The keyphasor's timing error that the alignment leaves, s RMS. A crossing is known to
    a sample (h/sqrt(12)); the rotor angle is a polynomial of p terms fitted through the n
    crossings (measurement.rotor_angle: a line on a steady record, up to degree 5 on a
    ramp), whose error, averaged over the record, has variance p/n of one crossing's. An
    alignment that takes up ``aligned`` of its terms (the angle and drift, ALIGNED_TERMS;
    the ramp's windows all of them, twin.analysis.ramp_evaluator) leaves p - aligned (at
    least 1) of the p: on a ramp's quintic fitted by MuJoCo runs, twice the error of one
    crossing averaged over all."""
    pulses = int(np.sum(meas["keyphasor"] > 0)) if "keyphasor" in meas else 0
    left = max(int(meas.meta.get("angle_terms", ALIGNED_TERMS)) - aligned, 1)
    return meas.step * np.sqrt(left / (12 * max(pulses, 1)))


def speed_departure(meas) -> tuple[float, float]:
    """(the speed's RMS departure from its straight line in time (a steady speed, or a
    ramp's sweep), relative to the mean speed; the departure's RMS frequency, Hz, under a
    Hann window): (0, 0) for a rotor angle that is a parabola in time."""
    t = meas.t
    omega = np.gradient(np.asarray(meas["theta"], float), t)
    mean = float(np.mean(omega))
    departure = omega - np.polyval(np.polyfit(t - t.mean(), omega, 1), t - t.mean())
    if not mean or not np.any(np.abs(departure) > 1e-9 * abs(mean)):
        return 0.0, 0.0
    power = np.abs(np.fft.rfft(departure * np.hanning(len(departure)))) ** 2
    f = np.fft.rfftfreq(len(departure), meas.step)
    return float(np.std(departure) / abs(mean)), float(np.sqrt(np.sum(f ** 2 * power) / np.sum(power)))


def channel_rms(meas) -> np.ndarray:
    """Each channel's RMS about its mean (4,), m (a channel at a time)."""
    return np.array([np.std(meas.channels[c]) for c in DISPLACEMENTS])


def kept_power(meas) -> float:
    """The record's squared displacements about each channel's mean, over the kept samples, m^2."""
    return float(sum(np.sum(analysis.demeaned(meas.channels[c], meas.mask) ** 2) for c in DISPLACEMENTS))


def model_floor_rms(meas, aligned: int = ALIGNED_TERMS) -> np.ndarray:
    """The model's floor per channel, m: MODEL_FLOOR of each channel's RMS, and the
    keyphasor's timing that the alignment leaves (``keyphasor_timing_s``) times the
    channel's rate of change with the angle (~ its RMS for 1X)."""
    timing = 2 * np.pi * float(np.mean(meas["speed_rpm"])) / 60 * keyphasor_timing_s(meas, aligned)
    return channel_rms(meas) * np.hypot(MODEL_FLOOR, timing)


#: the quasi-steady windows' error on a ramp, as a share of each channel's RMS: a part
#: that stays (the windows' held coefficients) and one per unit of sweep rate eta
#: (twin.analysis.ramp_evaluator). Against the independent plant (tests/plant.py) a
#: spin-down 3000 -> 1500 rpm through the 33 Hz modes leaves 0.36% at eta = 0.0052 and
#: 0.56% at eta = 0.021 (with the lag correction of twin.linear.harmonic); these give
#: twice that
RAMP_WINDOW_FLOOR, QUASI_STEADY_ERROR = 0.005, 0.5


def quasi_steady_share(eta: float) -> float:
    """The ramp windows' error, as a share of the signal, at sweep rate ``eta``."""
    return RAMP_WINDOW_FLOOR + QUASI_STEADY_ERROR * eta


def quasi_steady_floor_rms(meas, eta: float) -> np.ndarray:
    """The ramp windows' error per channel, m, at sweep rate ``eta``."""
    return channel_rms(meas) * quasi_steady_share(eta)


class ModelSpace:
    """The models a diagnosis builds: the machine with the base model's effects and added
    ones. Subclasses give ``machine``, ``base`` and ``evaluator``."""

    machine: object
    base: list[str]

    def machine_with(self, extra: dict[str, dict]):
        """The machine with the base model's effects, the always-on ones' settings (the
        unbalance's scale or balance state), and ``extra``'s parameters (a fitted balance
        state: the total unbalance per plane)."""
        eff = {n: dict(self.machine.effects.get(n, {})) for n in self.base}
        for n, p in self.machine.effects.items():
            if n in ALWAYS_ON:
                eff[n] = dict(p)
        for n, p in extra.items():
            eff.setdefault(n, {}).update(p)
        return self.machine.with_effects(eff)

    def names_with(self, extra) -> list[str]:
        return list(dict.fromkeys([*self.base, *extra]))

    @property
    def fits(self) -> dict:
        """The fits made of these models, by what each was fitted from (fitting.fit_candidate)."""
        if "_fits" not in self.__dict__:
            self._fits = {}
        return self._fits

    def sse(self, extra: dict[str, dict], names=None) -> float:
        names = names or self.names_with(extra)
        return float(np.sum(self.evaluator(names).sse(self.machine_with(extra), names)))

    def signals(self, machine, names, shift) -> list[np.ndarray]:
        """The model's signals (4, N) over each whole record, at the alignment ``shift``."""
        return [part.whole_record_signals(machine, names, s) for part, s in zip(self.parts, self.split(names, shift))]

    def held(self, params: dict, shift) -> Held:
        """The model with the base's effects and ``params``'s, at the alignment ``shift``."""
        return Held(params, self.names_with(params), shift)

    def change(self, base: Held, fit: Held) -> Change:
        """What ``fit`` changes against ``base`` in every record, their statistics added
        (each record weighed by its own noise)."""
        return combined([part.record_change(base, b, fit, f)
                         for part, b, f in zip(self.parts, self.split(base.names, base.shift),
                                               self.split(fit.names, fit.shift))])

    def hear_model(self, machine, names, shift) -> None:
        """Read each record's probe noise also near the shaft orders, in this model's residual."""
        for part, signals in zip(self.parts, self.signals(machine, names, shift)):
            part.hear_residual(signals)


class Problem(ModelSpace):
    """One measurement, one base model; the error of any added effects.

    ``noise_rms`` is the noise the gates count, per channel: the probe noise (the white
    level, or the level near the shaft orders where it is higher: coloured noise) and the
    model's own floor. ``noise_floor_nrmse`` is the probe noise alone, as the report gives it."""

    def __init__(self, meas, machine, model_names, ramp_windows: bool = True, field_free: bool = False):
        self.meas, self.machine = meas, machine
        self.base = [n for n in model_names if n not in (*ALWAYS_ON, "touchdown")]
        self.probe_noise_rms, self.noise_floor_nrmse = noise_floor(meas)
        self.aligned_terms = ALIGNED_TERMS        # the angle's terms the alignment takes up
        self.floor_rms = model_floor_rms(meas)
        self.n_kept = len(meas) if meas.mask is None else int(np.sum(meas.mask))
        self.hear_noise(self.probe_noise_rms)
        self.evaluators = Evaluators(meas, window=TIME_DOMAIN_WINDOW_S, machine=machine if ramp_windows else None,
                                     field_free=field_free)
        if self.evaluators.engine == RampEvaluator.kind:     # the quasi-steady windows' own error
            self.aligned_terms = ALIGNED_TERMS + len(angle_term_bounds(meas))    # the windows align its every term
            self.floor_rms = np.hypot(model_floor_rms(meas, self.aligned_terms),
                                      quasi_steady_floor_rms(meas, self.evaluators.sweep_rate))
            self.hear_noise(self.probe_noise_rms)
        self.engine = self.evaluators.engine
        self.measured_power = self.evaluators.measured_power
        wander, spread = self.wander_error()
        self.model_error = ModelError(MODEL_FLOOR, keyphasor_timing_s(meas, self.aligned_terms), wander, spread)
        self.white_floor = WHITE_FLOOR * channel_rms(meas)
        self.local_noise: LocalNoise | None = None

    def wander_error(self) -> tuple[float, float]:
        """(relative error, spread Hz) of what a changing speed leaves in the model's lines:
        a steady fit's quasi-static miss of a wandering speed (RESPONSE_SLOPE times the
        speed's relative departure), a ramp's quasi-steady windows' error; either follows
        the speed, so it spreads over twice the departure's RMS frequency and the record's
        resolution. (0, 0) for MuJoCo runs, which follow the speed."""
        departure, f_rms = speed_departure(self.meas)
        spread = 2 * f_rms + 2 / self.meas.duration
        if self.engine == "harmonic":
            return RESPONSE_SLOPE * departure, spread
        if self.engine == RampEvaluator.kind:
            return quasi_steady_share(self.evaluators.sweep_rate), spread
        return 0.0, 0.0

    def hear_noise(self, probe_noise_rms: np.ndarray) -> None:
        """Set the gates' noise from a probe noise RMS per channel, m, and the model's floor."""
        self.noise_rms = np.hypot(probe_noise_rms, self.floor_rms)
        self.noise = NoiseStatistics.of(self.noise_rms, self.n_kept)

    def hear_residual(self, model: np.ndarray) -> None:
        """Read the noise where each line sits in the residual of ``model`` (4, N): the
        local level the tests weigh each frequency by (twin.analysis.local_noise), with
        every line a model can place left out on a steady record; the random part of the
        record as the noise floor (rung modes and drift included); and the probe noise near
        the shaft orders for the fits' tolerances and the joint weights (where it is higher
        there than the white level: coloured noise)."""
        f_rot, _ = frequencies(self.meas)
        residual = analysis.record_residual(self.meas, model)
        lines = self.line_frequencies()
        self.local_noise = LocalNoise(residual, self.meas.fs, lines, self.meas.mask, spacing_hz=f_rot)
        self.record_noise = RecordNoise(self.local_noise, self.white_floor, self.model_error, self.machine.tolerances)
        if lines is not None:
            random_power = self.n_kept * float(np.sum(self.local_noise.random_variance()))
            self.noise_floor_nrmse = max(self.noise_floor_nrmse, math.sqrt(random_power / kept_power(self.meas)))
        near_orders = analysis.local_noise_rms(residual, self.meas.fs, [k * f_rot for k in SHAFT_ORDERS])
        self.hear_noise(np.maximum(self.probe_noise_rms, near_orders))

    def line_frequencies(self) -> np.ndarray | None:
        """Every frequency, Hz, at which a model can place a line in this record (the
        harmonic evaluator's lines on a steady record); None when the lines sweep."""
        if self.engine != "harmonic":
            return None
        return self.evaluators.main.nu / (2 * np.pi)

    def record_change(self, base: Held, base_shift, fit: Held, fit_shift) -> Change:
        """What ``fit`` (at its alignment ``fit_shift`` in this record) changes against
        ``base`` (at ``base_shift``), on the stretch of record the fit's evaluator holds:
        by that evaluator when the base was fitted on it too, else from the base's signals
        there (at the evaluator's present alignment)."""
        evaluator = self.evaluator(fit.names)
        noise = self.record_noise
        fit_model = (self.machine_with(fit.params), fit.names)
        if self.evaluator(base.names) is evaluator:
            return evaluator.change((self.machine_with(base.params), base.names), base_shift, fit_model, fit_shift,
                                    noise)
        base_signals = evaluator.signals(self.machine_with(base.params), base.names)
        evaluator.set_shift(fit_shift)
        meas = evaluator.meas
        return spectral_change(meas.displacements(), base_signals, evaluator.signals(*fit_model), meas.mask, meas.fs,
                               noise)

    # the records, one by one ------------------------------------------------------------
    @property
    def parts(self) -> list["Problem"]:
        return [self]

    def split(self, names, shift) -> list[tuple[float, ...]]:
        return [tuple(shift)]

    def whole_record_signals(self, machine, names, shift) -> np.ndarray:
        evaluator = self.whole_record(names)
        evaluator.set_shift(shift)
        return evaluator.signals(machine, names)

    # evaluators -------------------------------------------------------------------------
    def evaluator(self, names) -> Evaluator:
        """The evaluator the fit of a model with these effects uses."""
        return self.evaluators.for_names(names)

    def whole_record(self, names) -> Evaluator:
        """An evaluator of the whole record for these effects (twin.analysis.evaluate)."""
        return self.evaluators.whole_record(names)

    def covers_record(self, evaluator: Evaluator) -> bool:
        return self.evaluators.covers_record(evaluator)

    def noise_seen_by(self, evaluator: Evaluator) -> NoiseStatistics:
        """The noise statistics of the stretch of record ``evaluator`` holds its model against."""
        return self.noise if self.covers_record(evaluator) else self.noise.over(len(evaluator.meas))


class JointProblem(ModelSpace):
    """Several records of one machine, one base model with shared parameters: each record
    a ``Problem`` of its own (its noise, its evaluators, its alignment), the squared errors
    summed with the weights of twin.analysis.joint_evaluator."""

    def __init__(self, records, machine, model_names, ramp_windows: bool = True):
        # the pull's field angle at each record's start is its own: the first record's is the
        # effect's parameter, each other steady record's an alignment shift of its own
        self.parts = [Problem(meas, machine, model_names, ramp_windows, field_free=i > 0)
                      for i, meas in enumerate(records)]
        self.machine, self.base = machine, self.parts[0].base
        self.engine = "+".join(dict.fromkeys(p.engine for p in self.parts))
        self._joint: dict[tuple, JointEvaluator] = {}

    def weights(self) -> np.ndarray:
        """Each record's weight: the pooled noise variance over its own (per sample, the
        pooled variance is the one whose weights average to one)."""
        n = np.array([p.noise.n_samples for p in self.parts], float)
        var = np.array([p.noise.noise_var for p in self.parts])
        return float(n.sum() / np.sum(n / var)) / var

    def split(self, names, shift) -> list[tuple[float, ...]]:
        return self.evaluator(names).split(shift)

    def joint(self, members: list[Evaluator]) -> JointEvaluator:
        key = tuple(id(m) for m in members)
        if key not in self._joint:
            self._joint[key] = JointEvaluator(members, self.weights)
        return self._joint[key]

    def evaluator(self, names) -> JointEvaluator:
        return self.joint([p.evaluator(names) for p in self.parts])

    def whole_record(self, names) -> JointEvaluator:
        return self.joint([p.whole_record(names) for p in self.parts])

    def covers_record(self, evaluator: JointEvaluator) -> bool:
        return all(p.covers_record(m) for p, m in zip(self.parts, evaluator.members))

    def combined(self, noises: list[NoiseStatistics]) -> NoiseStatistics:
        """The records' noise as the weighted joint squared error sees it."""
        n = sum(s.n_samples for s in noises)
        noise_sse = float(np.dot(self.weights(), [s.noise_sse for s in noises]))
        return NoiseStatistics(n, noise_sse, noise_sse / (4 * n))

    @property
    def noise(self) -> NoiseStatistics:
        return self.combined([p.noise for p in self.parts])

    def noise_seen_by(self, evaluator: JointEvaluator) -> NoiseStatistics:
        return self.combined([p.noise_seen_by(m) for p, m in zip(self.parts, evaluator.members)])

    @property
    def measured_power(self) -> float:
        return float(np.dot(self.weights(), [p.measured_power for p in self.parts]))

    @property
    def noise_floor_nrmse(self) -> float:
        """The probe noise's NRMSE over all records, as the joint error weighs them."""
        powers = np.array([p.measured_power for p in self.parts]) * self.weights()
        floors = np.array([p.noise_floor_nrmse for p in self.parts])
        return float(np.sqrt(np.sum(powers * floors ** 2) / np.sum(powers)))


# the candidates ------------------------------------------------------------------------
@dataclass(frozen=True)
class SkippedEffect:
    """A candidate the record is too short for."""
    effect: str
    needs_s: float
    why: str

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        return f"not fitted    {self.effect}: {self.why}"


def candidates_for(model_names, record: str = "vibration") -> list[str]:
    """The catalogue effects with fitted parameters that the model lacks, and the always-on
    ones that have fitted parameters (the unbalance: the model has it, but only at the
    machine file's balance state, the least-known number of any machine), of those a
    ``record`` of this kind shows (``Effect.seen_in``). Installed packages' effects (the
    ``twin.effects`` entry points) are candidates too."""
    load_entry_points()
    have = set(model_names) - set(ALWAYS_ON)
    return [n for n, cls in REGISTRY.items() if n not in have and cls.kind != "contact"
            and record in cls.seen_in and any(p.fit for p in cls.params.values())]


def long_enough(meas, candidates) -> tuple[list[str], list[SkippedEffect]]:
    """Split candidates into those the record can hold and those it cannot (with why)."""
    f_rot, f_slip = frequencies(meas)
    T = meas.duration
    keep, skipped = [], []
    for c in candidates:
        need = lookup(c).min_record_s(f_rot, f_slip)
        if T >= need:
            keep.append(c)
        else:
            skipped.append(SkippedEffect(c, need, f"the record ({T:.1f} s) is shorter than {c} needs ({need:.1f} s"
                                         + (f", one beat period 1/f_slip at f_slip = {f_slip:.4f} Hz)"
                                            if lookup(c).min_record_s is not Effect.min_record_s else ")")))
    if candidates and not keep:
        need = min(sk.needs_s for sk in skipped)
        each = ", ".join(f"{sk.effect} {sk.needs_s:.1f} s" for sk in skipped)
        raise RecordTooShort(f"{meas.meta.get('source', 'record')}: the record lasts {T:.2f} s, too short to fit "
                             f"any effect; it needs at least {need:.2f} s ({each})")
    return keep, skipped
