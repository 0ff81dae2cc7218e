"""Model updating from measured frequency responses: which of the loop's numbers are wrong,
which of its effects are missing, and by how much, judged like the diagnosis.

The misfit of a model is chi2 = sum over the responses and lines of 2 |H - H_model|^2 / sigma^2,
sigma the measurement's standard error with the model's own floor
(twin.analysis.identify.measured, AxisResponses.channels), chi-square with two
degrees a line when the model is right. A candidate change (a machine value, a missing
loop effect) is fitted by least squares and counts when it lowers chi2 by more than
chi-square's quantile of its parameter count at P_FALSE (twin.analysis.diagnosis.judging):
a likelihood-ratio test whose power grows with the averages and the lines. Forward
selection: the most significant candidate joins, the others are fitted again on top,
until none counts. Then every kept change is fitted jointly; the uncertainty is the
Gauss-Newton covariance (scaled by chi2/dof when that is above 1), and two kept changes
whose estimates correlate beyond SEPARABLE are named as ones the data cannot tell apart.
A candidate whose drop is within the test's threshold of the one kept explains the
responses as well: it is named too. For a candidate not kept the report gives the smallest
change the test would have found with 90% power (the non-central chi-square of one degree:
delta sqrt(I) = sqrt(threshold) + 1.28, I its Fisher information with the kept ones fitted),
or says that the kept changes take it up (its correlation with them beyond SEPARABLE).

Machine values are fitted as factors on the file's (k_s and k_i through the bias current
and the gap, the magnet gain held: k_s ~ i0^2/g0^3, k_i ~ i0/g0^2); a missing lag as its
time constant, from 0 (no lag) up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from twin.analysis.diagnosis.judging import P_FALSE, threshold
from twin.analysis.diagnosis.problem import candidates_for
from twin.analysis.quantiles import chi2_sf, matched_chi2_isf
from twin.core.slip import slip_hz
from twin.core.units import RPM
from twin.effects import ALWAYS_ON, build_effects, lookup
from twin.linear.model import LinearModel
from twin.linear.responses import injection_responses

SEPARABLE = 0.95              # |correlation| of two kept changes beyond which the data cannot tell them apart
MAX_CHANGES = 6               # changes a selection keeps, at most
POWER_Z = 1.2816              # the normal quantile of 90% power
#: the machine's loop values an update may change: name -> (what it is, how it is set)
MACHINE_VALUES = {
    "k_s": "the negative stiffness k_s (through amb.bias_current and amb.gap)",
    "k_i": "the current gain k_i (through amb.bias_current and amb.gap)",
    "controller.sensor_gain": "the probes' gain K_t",
    "controller.amplifier_gain": "the amplifier's gain K_a",
    "rotor.mass": "the rotor's mass",
    "rotor.J_transverse": "the rotor's transverse inertia",
}


@dataclass(frozen=True)
class Change:
    """One candidate of the update: a machine value (``effect`` None) or a missing effect's
    one fitted parameter, with its fitted value and standard error (in the file's units)."""
    name: str
    what: str
    effect: str | None = None
    key: str | None = None
    value: float = math.nan
    file_value: float = math.nan
    stderr: float = math.nan
    unit: str = ""

    @property
    def relative(self) -> float:
        """value / file value - 1 (a machine value), NaN for an effect."""
        return self.value / self.file_value - 1 if self.effect is None and self.file_value else math.nan

    def to_dict(self) -> dict:
        return {"name": self.name, "what": self.what, "effect": self.effect, "key": self.key, "value": self.value,
                "file_value": None if math.isnan(self.file_value) else self.file_value,
                "stderr": self.stderr, "unit": self.unit,
                "relative_change": None if math.isnan(self.relative) else self.relative}

    def format(self) -> str:
        if self.effect is None:
            return (f"{self.name:<26} {self.file_value:.6g} -> {self.value:.6g} {self.unit} "
                    f"({100 * self.relative:+.2f}% +- {100 * self.stderr / self.file_value:.2f}%)")
        return f"{self.name:<26} {self.key} = {self.value:.6g} +- {self.stderr:.2g} {self.unit}  (missing effect)"


@dataclass(frozen=True)
class Tested:
    """A candidate's test in the round it was decided: its drop of chi2, the threshold, the
    p-value, and (not kept) the smallest change the test finds with 90% power."""
    name: str
    statistic: float
    threshold: float
    p_value: float
    kept: bool
    detectable: float = math.nan      # relative (machine value) or in the parameter's unit (effect)

    def to_dict(self) -> dict:
        """Not finite (NaN: kept; inf: not separable from the kept changes) as None, with
        ``separable`` saying which."""
        out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}
        return {**out, "separable": not math.isinf(self.detectable)}


@dataclass
class Update:
    """The update's verdict: the changes kept (jointly fitted), the tests, chi2 before and after."""
    changes: list[Change]
    tests: list[Tested]
    chi2_file: float
    chi2_updated: float
    dof: int
    cannot_separate: list[tuple[str, str, float]] = field(default_factory=list)
    explained_equally_by: list[str] = field(default_factory=list)
    p_false: float = P_FALSE
    chi2_variance: float = math.nan    # chi2's variance for a right model (2 dof with known standard errors)

    @property
    def chi2_mean(self) -> float:
        """chi2's mean for a right model with the kept changes fitted: dof less their count."""
        return max(self.dof - len(self.changes), 1)

    @property
    def chi2_spread(self) -> float:
        """chi2's standard deviation for a right model."""
        return math.sqrt(2 * self.dof if math.isnan(self.chi2_variance) else self.chi2_variance)

    @property
    def chi2_limit(self) -> float:
        """The chi2 a right model stays below but at the false-claim rate: the quantile of a
        scaled chi-square of its mean and variance (twin.analysis.quantiles.matched_chi2_isf)."""
        return float(matched_chi2_isf(self.p_false, self.chi2_mean, self.chi2_spread ** 2))

    @property
    def partial(self) -> bool:
        """Whether the updated model still misses the responses beyond their noise: chi2 above
        ``chi2_limit`` (something the catalogue lacks, or a value it does not vary)."""
        return self.chi2_updated > self.chi2_limit

    def to_dict(self) -> dict:
        return {"changes": [c.to_dict() for c in self.changes], "tests": [t.to_dict() for t in self.tests],
                "chi2_file": self.chi2_file, "chi2_updated": self.chi2_updated, "dof": self.dof,
                "chi2_limit": self.chi2_limit, "chi2_mean": self.chi2_mean, "chi2_spread": self.chi2_spread,
                "partial": self.partial,
                "cannot_separate": [list(p) for p in self.cannot_separate],
                "explained_equally_by": self.explained_equally_by, "false_claim_rate": self.p_false}

    def format(self) -> str:
        L = [f"update        chi2 {self.chi2_file:.4g} -> {self.chi2_updated:.4g} on {self.dof} degrees "
             f"(a right model: {self.chi2_mean:.0f} +- {self.chi2_spread:.0f}); each change tested at a false-claim "
             f"rate of {self.p_false:g}"]
        if not self.changes and not self.partial:
            L.append("              no change counts: the machine file explains the responses")
        if self.partial:
            L.append(f"              partial: chi2 {self.chi2_updated:.4g} stays above {self.chi2_limit:.4g}, what a right "
                     f"model passes but at that rate: the {'update' if self.changes else 'file'} explains the "
                     "responses only in part (an effect the catalogue lacks, or a value the update does not vary)")
        L += [f"  changed     {c.format()}" for c in self.changes]
        for a, b, r in self.cannot_separate:
            L.append(f"  cannot tell {a} from {b} apart (correlation {r:+.3f})")
        if self.explained_equally_by:
            L.append(f"  as well by  {', '.join(self.explained_equally_by)}")
        for t in self.tests:
            if not t.kept and not math.isnan(t.detectable):
                L.append(f"  not found   {t.name}: drop {t.statistic:.3g} < {t.threshold:.3g}; {_detectable_text(t)}")
        return "\n".join(L)


def _detectable_text(t: Tested) -> str:
    """What the test would have found of a candidate it did not keep."""
    if math.isinf(t.detectable):
        return f"the kept changes take it up (they correlate with it beyond {SEPARABLE:g}): not separable here"
    if t.name in MACHINE_VALUES:
        return f"the test finds a change of {100 * t.detectable:.2g}% with 90% power"
    key, unit = lag_parameter(t.name)
    bound = "lower" if unit == "Hz" else "longer"
    return f"the test finds a {t.name} of {key} {t.detectable:.3g} {unit} or {bound} with 90% power"


# the model of a set of changes ------------------------------------------------------------
def machine_with(machine, factors: dict[str, float]):
    """The machine with its loop values times ``factors`` (MACHINE_VALUES' names)."""
    a, b = factors.get("k_s", 1.0), factors.get("k_i", 1.0)
    if a != 1.0 or b != 1.0:   # k_s ~ i0^2/g0^3 and k_i ~ i0/g0^2, the magnet gain held
        amb = machine["amb"]
        machine = machine.with_value("amb.gap", amb["gap"] * a / b ** 2)
        machine = machine.with_value("amb.bias_current", amb["bias_current"] * a ** 2 / b ** 3)
    for name, f in factors.items():
        if name in ("k_s", "k_i") or f == 1.0:
            continue
        section, _, key = name.partition(".")
        machine = machine.with_value(name, machine[section][key] * f)
    return machine


def lag_parameter(effect: str) -> tuple[str, str]:
    """(key, unit) of a loop effect's one fitted parameter."""
    keys = [k for k, p in lookup(effect).params.items() if p.fit]
    if len(keys) != 1:
        raise ValueError(f"effect {effect!r}: an update fits effects of one parameter")
    return keys[0], lookup(effect).params[keys[0]].unit


def effect_value(effect: str, tau: float) -> float:
    """The effect's parameter for a time constant tau s: a bandwidth (Hz) 1/(2 pi tau), a time tau."""
    _, unit = lag_parameter(effect)
    if unit == "Hz":
        return 1.0 / (2 * math.pi * tau) if tau > 0 else math.inf
    return tau


class Problem:
    """The misfit of a machine and its effects to the measured responses of one or more
    injection records (twin.analysis.identify.measured.AxisResponses)."""

    def __init__(self, measured, machine, names):
        self.measured, self.machine, self.names = list(measured), machine, list(names)
        self._data = []
        for m in self.measured:
            H = np.concatenate([h for _, h, _ in m.channels()])
            sigma = np.concatenate([s for _, _, s in m.channels()])
            self._data.append((H, np.maximum(sigma, 1e-300)))
        self.dof = 2 * sum(len(H) for H, _ in self._data)
        self.variance = sum(len(H) * m.line_variance for (H, _), m in zip(self._data, self.measured))

    def model_responses(self, machine, names, lags: dict[str, float]):
        """Per record axis, the model's responses as its channels stack (probes', then currents')."""
        out = []
        effects = build_effects(machine, [n for n in [*names, *lags] if n not in ALWAYS_ON])
        for effect, tau in lags.items():
            key, _ = lag_parameter(effect)
            effects[effect].p[key] = effect_value(effect, tau)
        for m in self.measured:
            rpm = m.rpm
            model = LinearModel(machine, effects, rpm * RPM, slip_hz(machine, rpm) if rpm > 0 else 0.0)
            r = injection_responses(model, m.f_hz, m.axis, m.at)
            stacked = [r.probes_v[:, k] for k in range(4)]
            if m.currents is not None:
                stacked += [r.currents_a[:, k] for k in range(4)]
            out.append(np.concatenate(stacked))
        return out

    def residuals(self, machine, names, lags) -> np.ndarray:
        """The whitened residuals, real and imaginary parts (chi2 = their sum of squares)."""
        parts = []
        for (H, sigma), Hm in zip(self._data, self.model_responses(machine, names, lags)):
            r = (H - Hm) / (sigma / math.sqrt(2))
            parts += [r.real, r.imag]
        return np.concatenate(parts)


@dataclass
class _Fit:
    names: list[str]          # the changes fitted
    x: np.ndarray             # log factors (machine values), time constants (effects)
    chi2: float
    jac: np.ndarray


def _decode(problem: Problem, names: list[str], x: np.ndarray):
    factors = {n: math.exp(v) for n, v in zip(names, x) if n in MACHINE_VALUES}
    lags = {n: max(float(v), 0.0) for n, v in zip(names, x) if n not in MACHINE_VALUES}
    return machine_with(problem.machine, factors), lags


def _fit(problem: Problem, names: list[str], start: dict[str, float]) -> _Fit:
    """Least squares of the changes ``names`` from ``start`` (log factors, time constants)."""
    from scipy.optimize import least_squares

    def fun(x):
        machine, lags = _decode(problem, names, x)
        return problem.residuals(machine, problem.names, lags)

    best = None
    for x0 in _starts(names, start):
        lo = [-1.0 if n in MACHINE_VALUES else 0.0 for n in names]
        hi = [1.0 if n in MACHINE_VALUES else 0.02 for n in names]
        scale = [1e-2 if n in MACHINE_VALUES else 1e-4 for n in names]
        sol = least_squares(fun, x0, bounds=(lo, hi), x_scale=scale, method="trf", xtol=1e-12, ftol=1e-12,
                            gtol=1e-12, max_nfev=200)
        fit = _Fit(names, sol.x, float(np.sum(sol.fun ** 2)), sol.jac)
        if best is None or fit.chi2 < best.chi2:
            best = fit
    return best


def _starts(names, start) -> list[np.ndarray]:
    """Starting points: the given values, and for a new lag each of its fit grid's time constants."""
    base = np.array([start.get(n, 0.0) for n in names], float)
    new = [i for i, n in enumerate(names) if n not in MACHINE_VALUES and n not in start]
    if not new:
        return [base]
    out = []
    i = new[0]
    for v in lookup(names[i]).fit_grid.get(lag_parameter(names[i])[0], (1e-4,)):
        x = base.copy()
        x[i] = 1.0 / (2 * math.pi * v) if lag_parameter(names[i])[1] == "Hz" else v
        out.append(x)
    return out


def candidates(problem: Problem) -> list[str]:
    """The machine values and the loop effects the machine lacks that an injection record shows."""
    lags = [n for n in candidates_for(problem.names, record="frequency_response")
            if n not in ALWAYS_ON and "vibration" not in lookup(n).seen_in]
    return [*MACHINE_VALUES, *lags]


def update(measured, machine, names, progress=None) -> Update:
    """The update of ``machine`` (with the effects ``names``) to the measured responses."""
    say = progress or (lambda s: None)
    problem = Problem(measured, machine, names)
    chi2_file = float(np.sum(problem.residuals(machine, names, {}) ** 2))
    kept: list[str] = []
    current = _Fit([], np.zeros(0), chi2_file, np.zeros((problem.dof, 0)))
    pool = candidates(problem)
    tests: dict[str, Tested] = {}
    equal: list[str] = []
    while len(kept) < MAX_CHANGES:
        trials = {}
        for name in pool:
            if name in kept:
                continue
            say(f"fitting {name}")
            start = dict(zip(current.names, current.x))
            trials[name] = _fit(problem, [*kept, name], start)
        if not trials:
            break
        drops = {n: current.chi2 - f.chi2 for n, f in trials.items()}
        best = max(drops, key=drops.get)
        limit = threshold(1)
        for n, d in drops.items():
            tests[n] = Tested(n, float(d), limit, float(chi2_sf(max(d, 0.0), 1)), False)
        if drops[best] <= limit:
            break
        equal = [n for n, d in drops.items() if n != best and d > limit and drops[best] - d < limit]
        kept.append(best)
        tests[best] = Tested(best, float(drops[best]), limit, float(chi2_sf(max(drops[best], 0.0), 1)), True)
        current = trials[best]
    say("the kept changes' uncertainty")
    changes, separate = _changes(problem, current)
    tested = [t if t.kept else replace(t, detectable=_detectable(problem, current, t.name)) for t in tests.values()]
    return Update(changes, tested, chi2_file, current.chi2, problem.dof, separate, equal,
                  chi2_variance=problem.variance)


def _changes(problem: Problem, fit: _Fit) -> tuple[list[Change], list[tuple[str, str, float]]]:
    if not fit.names:
        return [], []
    J = fit.jac
    scale = max(1.0, fit.chi2 / max(problem.dof - len(fit.names), 1))
    cov = np.linalg.pinv(J.T @ J) * scale
    sd = np.sqrt(np.diag(cov))
    out = []
    for i, name in enumerate(fit.names):
        if name in MACHINE_VALUES:
            file_value = _file_value(problem.machine, name)
            value = file_value * math.exp(fit.x[i])
            out.append(Change(name, MACHINE_VALUES[name], value=value, file_value=file_value,
                              stderr=value * sd[i], unit=_unit(name)))
        else:
            key, unit = lag_parameter(name)
            tau = max(float(fit.x[i]), 0.0)
            value = effect_value(name, tau)
            err = sd[i] if unit == "s" else (value * sd[i] / tau if tau > 0 else math.inf)
            out.append(Change(name, lookup(name).params[key].doc, effect=name, key=key, value=value,
                              stderr=err, unit=unit))
    corr = cov / np.outer(sd, sd)
    separate = [(fit.names[i], fit.names[j], float(corr[i, j])) for i in range(len(sd)) for j in range(i)
                if abs(corr[i, j]) > SEPARABLE]
    return out, separate


def _detectable(problem: Problem, fit: _Fit, name: str) -> float:
    """The smallest change of ``name`` the test finds with 90% power, the kept changes fitted:
    relative for a machine value, in its parameter's unit for an effect."""
    names = [*fit.names, name]

    def residuals_at(value):
        x = np.append(fit.x, value)
        machine, lags = _decode(problem, names, x)
        return problem.residuals(machine, problem.names, lags)

    if name in MACHINE_VALUES:
        step = 1e-4
        column = (residuals_at(step) - residuals_at(-step)) / (2 * step)
    else:        # a lag from none: one-sided
        step = 2e-6
        column = (residuals_at(step) - residuals_at(0.0)) / step
    J = np.column_stack([fit.jac, column]) if fit.names else column[:, None]
    info = J.T @ J
    kept_block = info[:-1, :-1]
    schur = info[-1, -1] - (info[-1, :-1] @ np.linalg.pinv(kept_block) @ info[:-1, -1] if fit.names else 0.0)
    if schur <= (1 - SEPARABLE ** 2) * info[-1, -1]:   # the kept changes take it up: not separable from them
        return math.inf
    delta = (math.sqrt(threshold(1)) + POWER_Z) / math.sqrt(schur)
    if name in MACHINE_VALUES:
        return math.exp(delta) - 1
    return effect_value(name, delta)


def _file_value(machine, name: str) -> float:
    if name == "k_s":
        return machine.k_s
    if name == "k_i":
        return machine.k_i
    section, _, key = name.partition(".")
    return float(machine[section][key])


def _unit(name: str) -> str:
    return {"k_s": "N/m", "k_i": "N/A", "controller.sensor_gain": "V/m", "controller.amplifier_gain": "A/V",
            "rotor.mass": "kg", "rotor.J_transverse": "kg m^2"}[name]


def updated_machine(update_: Update, machine, names):
    """The machine file with the update's changes: the machine values set, the missing effects
    added with their fitted parameter."""
    factors = {c.name: c.value / c.file_value for c in update_.changes if c.effect is None}
    out = machine_with(machine, factors)
    added = {c.effect: {**out.effects.get(c.effect, {}), c.key: c.value} for c in update_.changes if c.effect}
    return out.with_effects({**out.effects, **added}) if added else out
