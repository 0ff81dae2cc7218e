"""Fitting a candidate effect: its parameters, those of the effects already in the model,
and the rotor-angle alignment, jointly.

The variables split in two. Complex amplitudes that the model is linear in (an effect's
``complex_pairs``: (a, psi) with psi an angle is c = a e^{j psi}, a runout's; (x, y) with
neither an angle is c = x + j y, the unbalance's) are solved by least squares at every
trial; the others are searched: every combination of their starting grids is scored, and
the best few are refined, together with the evaluator's alignment shifts. On the fast
paths (harmonic, ramp windows) by Levenberg-Marquardt on the evaluator's normal
equations, the shifts that only turn the lines among the unknowns and the others (a drift
of omega) by a simplex in turn (``descend_and_align``); by MuJoCo runs by a bounded
simplex (Nelder-Mead, ``refine``). Either stops when its squared errors agree to
TOLERANCE of the noise variance.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from twin.analysis.diagnosis.problem import Problem
from twin.analysis.evaluator import Evaluator, equilibrated_solve
from twin.effects import ALWAYS_ON, lookup

SHIFT_STEP = 0.3          # initial simplex step of an alignment shift (units of its bound)
RESTARTS = 2              # fresh simplices from where a refinement stopped, at most
#: a refinement stops when its simplex's squared errors agree to this share of the noise
#: variance: a change of the chi-square statistic (twin.analysis.diagnosis.judging) no
#: judgement can feel; the parameters are then known to a fraction of their own scatter
TOLERANCE = 0.01
DIFFERENCE_STEP = 1e-3    # finite-difference step of a searched value, as a share of its simplex step
DAMPING = 1e-3            # Levenberg-Marquardt's first damping, relative to the normal equations' diagonal
ALTERNATIONS = 4          # rounds of descent and alignment, at most (a harmonic fit's shifts)
REJECTIONS = 6            # steps a Levenberg-Marquardt iteration tries (its damping x4 each), at most
#: the omega drift's simplex also stops only when its points agree to this share of the
#: bound: on the function values alone two points straddling the optimum stopped it short
SHIFT_XATOL = 1e-3
SIMPLEX_XATOL = 1e-4      # and a fit by MuJoCo runs when its points agree to this (in their units)

Variable = tuple[str, str]    # (effect, parameter)


@dataclass(frozen=True)
class Fit:
    """One fitted model: an effect (None: the model as it is) on top of the base model."""
    effect: str | None
    fitted: dict[str, dict[str, float]]   # the parameters of the effect and of the effects it needs
    params: dict[str, dict[str, float]]   # every added effect's parameters in the fitted model
    sse: float                            # squared error, m^2 (summed over channels and samples)
    n_params: int                         # parameters the effect adds
    names: list[str]                      # the effects the model runs
    shift: tuple[float, ...]              # the alignment (units of the evaluator's bounds; () if none)


# parameters of a fit -----------------------------------------------------------------
def fit_variables(effect: str) -> list[Variable]:
    """(effect, parameter) pairs a candidate fits: its own and those of the effects it needs."""
    out = []
    for r in lookup(effect).requires:
        if r not in ALWAYS_ON:
            out += fit_variables(r)
    out += [(effect, k) for k, p in lookup(effect).params.items() if p.fit]
    return list(dict.fromkeys(out))


def _wrap(effect, key, value):
    p = lookup(effect).params[key]
    return value % p.period if p.angle else value


def polar(effect: str, pair: tuple[str, str]) -> bool:
    """Whether a complex pair is (amplitude, phase), c = a e^{j psi}, rather than (x, y), c = x + j y."""
    return lookup(effect).params[pair[1]].angle


def normalise(effect_params: dict[str, dict]) -> dict[str, dict]:
    """Canonical values: angles wrapped to their period, polar amplitudes positive."""
    out = {}
    for e, ps in effect_params.items():
        ps = dict(ps)
        for a, psi in lookup(e).complex_pairs:
            if polar(e, (a, psi)) and ps.get(a, 0.0) < 0:
                ps[a], ps[psi] = -ps[a], ps.get(psi, 0.0) + math.pi
        out[e] = {k: _wrap(e, k, v) for k, v in ps.items()}
    return out


def complex_value(effect: str, pair: tuple[str, str], params: dict[str, float]) -> complex:
    """The complex amplitude a pair of ``params`` holds."""
    a, b = params.get(pair[0], 0.0), params.get(pair[1], 0.0)
    return a * complex(math.cos(b), math.sin(b)) if polar(effect, pair) else complex(a, b)


class FitSpace:
    """The variables of one fit on top of fixed values: the searched (nonlinear) ones, and
    the first members of complex pairs, solved as c = a e^{j psi} or c = x + j y."""

    def __init__(self, variables: list[Variable], fixed: dict[str, dict]):
        self.fixed = fixed
        self.phase_of = {(e, a): psi for e, _ in variables for a, psi in lookup(e).complex_pairs}
        self.linear = [v for v in variables if v in self.phase_of]
        phases = {(e, self.phase_of[(e, a)]) for (e, a) in self.linear}
        self.nonlinear = [v for v in variables if v not in self.linear and v not in phases]
        self.polar = [polar(e, (a, self.phase_of[(e, a)])) for e, a in self.linear]
        #: finite-difference step of each linear amplitude, in its unit (its Param's step)
        self.steps = np.array([lookup(e).params[a].step for e, a in self.linear])

    def set_amplitude(self, p: dict[str, dict], i: int, c: complex) -> None:
        """Write linear amplitude ``i`` (complex ``c``) into the parameters ``p``."""
        e, a = self.linear[i]
        second = self.phase_of[(e, a)]
        if self.polar[i]:
            p[e][a], p[e][second] = float(abs(c)), float(np.angle(c))
        else:
            p[e][a], p[e][second] = float(c.real), float(c.imag)

    def params(self, x, amplitudes=None) -> dict[str, dict]:
        """The parameters at searched values ``x`` (and solved complex ``amplitudes``)."""
        out = {e: dict(p) for e, p in self.fixed.items()}
        for (e, k), v in zip(self.nonlinear, x):
            out.setdefault(e, {})[k] = float(v)
        for (e, a) in self.linear:
            out.setdefault(e, {})
        if amplitudes is not None:
            for i, c in enumerate(amplitudes):
                self.set_amplitude(out, i, complex(c))
        return out

    def with_amplitudes(self, params: dict[str, dict], amplitudes) -> dict[str, dict]:
        """``params`` with the complex amplitudes set."""
        p = {e: dict(v) for e, v in params.items()}
        for i, c in enumerate(amplitudes):
            p.setdefault(self.linear[i][0], {})
            self.set_amplitude(p, i, complex(c))
        return p

    def bounds(self, n_shift: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(initial simplex steps, lower, upper bounds) of the searched values and the shifts."""
        spec = [lookup(e).params[k] for e, k in self.nonlinear]
        return (np.array([p.step for p in spec] + [SHIFT_STEP] * n_shift),
                np.array([p.lo for p in spec] + [-1.0] * n_shift),
                np.array([p.hi for p in spec] + [1.0] * n_shift))


# the fit ---------------------------------------------------------------------------------
def fit_candidate(problem: Problem, effect: str | None, fixed: dict[str, dict], frozen=frozenset()) -> Fit:
    """Fit ``effect`` on top of the base model plus ``fixed`` (already chosen effects).

    The parameters of the effects already in the model (and of ``fixed``) are fitted
    with it, from their present values, so that an effect fitted earlier without this
    one can settle; those in ``frozen`` ((effect, parameter) pairs) stay at ``fixed``'s
    values. ``effect=None`` refits the model as it is (the fair baseline). A fit asked
    for again (the same effect, fixed values and frozen ones, at the same noise: a
    verdict's rival refitted on top of nothing, as in the first round) is the kept one."""
    key = (effect, repr(fixed), tuple(sorted(frozen)), problem.noise.noise_var)
    if key not in problem.fits:
        problem.fits[key] = fitted_anew(problem, effect, fixed, frozen)
    return problem.fits[key]


def fitted_anew(problem: Problem, effect: str | None, fixed: dict[str, dict], frozen=frozenset()) -> Fit:
    """``fit_candidate``'s fit, made."""
    own = [v for v in fit_variables(effect) if v not in frozen] if effect is not None else []
    refit = [v for e in [*problem.base, *fixed] for v in fit_variables(e) if v not in own and v not in frozen]
    variables = list(dict.fromkeys([*refit, *own]))
    names = problem.names_with([*fixed, *[e for e, _ in variables]])
    evaluator = problem.evaluator(names)
    space = FitSpace(variables, {**{e: dict(problem.machine.effects.get(e, {})) for e in problem.base}, **fixed})
    objective = Objective(problem, evaluator, names, space)
    x = search(objective, starting_points(space, set(refit)), space)
    sse, amplitudes = objective(x)
    fitted = normalise(space.params(objective.searched(x), amplitudes))
    return Fit(effect=effect, fitted={e: fitted[e] for e in dict.fromkeys(e for e, _ in own)},
               params=fitted, sse=sse, n_params=len(own), names=names, shift=tuple(x[len(x) - objective.n_shift:]))


class Objective:
    """The squared error at searched values followed by the alignment shifts; the linear
    amplitudes solved at each trial. Returns (sse, amplitudes or None)."""

    def __init__(self, problem: Problem, evaluator: Evaluator, names, space: FitSpace):
        self.problem, self.evaluator, self.names, self.space = problem, evaluator, names, space
        self.n_shift = evaluator.n_shift

    def searched(self, x):
        return x[:len(x) - self.n_shift]

    def __call__(self, x):
        self.evaluator.set_shift(x[len(x) - self.n_shift:])
        params = self.space.params(self.searched(x))
        if self.space.linear:
            amplitudes, sse = linear_solve(self.problem, self.evaluator, self.names, params, self.space)
            return sse, amplitudes
        return float(np.sum(self.evaluator.sse(self.problem.machine_with(params), self.names))), None


def starting_points(space: FitSpace, refit: set[Variable]) -> list[np.ndarray]:
    """Starting points of the searched values: for a new effect its grid (or default),
    for a refitted one its present value."""
    grids = []
    for e, k in space.nonlinear:
        p = lookup(e).params[k]
        cur = space.fixed.get(e, {}).get(k)
        if (e, k) in refit:
            g = (cur if cur is not None else p.default,)
        else:
            g = lookup(e).fit_grid.get(k) or (p.default,)
            if cur is not None:
                g = (cur, *g)
        grids.append(tuple(dict.fromkeys(g)))
    return [np.array(x, float) for x in itertools.product(*grids)] if grids else [np.zeros(0)]


def search(objective: Objective, starts: list[np.ndarray], space: FitSpace) -> np.ndarray:
    """The best searched values and shifts: every start scored (shifts at zero), the best
    ``refine_starts`` of them refined (``descend_and_align`` on the fast paths, a bounded
    simplex by MuJoCo runs)."""
    n_shift = objective.n_shift
    start = [np.concatenate([x, np.zeros(n_shift)]) for x in starts]
    if not space.nonlinear and not n_shift:
        return np.zeros(0)
    scored = sorted(((objective(x)[0], tuple(x)) for x in start), key=lambda s: s[0])
    best_x, best_f = np.array(scored[0][1]), scored[0][0]
    steps, lo, hi = space.bounds(n_shift)
    evaluator = objective.evaluator
    tolerance = TOLERANCE * objective.problem.noise_seen_by(evaluator).noise_var
    refined = descend_and_align if evaluator.fast else refine_with_restarts
    for f0, x0 in scored[:evaluator.refine_starts]:
        x, f = refined(objective, np.array(x0), f0, steps, lo, hi, evaluator.max_trials, tolerance)
        if f < best_f:
            best_x, best_f = x, f
    return best_x


def refine_with_restarts(objective: Objective, x0: np.ndarray, f0: float, steps, lo, hi, max_trials: int,
                         tolerance: float) -> tuple[np.ndarray, float]:
    """A bounded simplex (``refine``), for fits by MuJoCo runs. A simplex can collapse on a
    face of the box (a shift at its bound) short of the optimum: where it stopped on a
    face, it is restarted from there with a fresh simplex, until it stays (at most
    RESTARTS times)."""
    x, f = refine(objective, x0, f0, steps, lo, hi, max_trials, tolerance, SIMPLEX_XATOL)
    for _ in range(RESTARTS if on_a_face(x, lo, hi) else 0):
        x_again, f_again = refine(objective, x, f, steps, lo, hi, max_trials, tolerance, SIMPLEX_XATOL)
        improved = f_again < f * (1 - 1e-9)
        x, f = (x_again, f_again) if f_again < f else (x, f)
        if not improved:
            break
    return x, f


def on_a_face(x, lo, hi) -> bool:
    """Whether a point lies on a face of the box (a value at its bound, within 1e-6 of the range)."""
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    return bool(np.any((x - lo <= 1e-6 * span) | (hi - x <= 1e-6 * span)))


def refine(objective, x0: np.ndarray, f0: float, steps, lo, hi, max_trials: int,
           tolerance: float, xatol: float = np.inf) -> tuple[np.ndarray, float]:
    """A bounded simplex (Nelder-Mead) from x0, its first steps ``steps`` pointed into the
    box, on ``objective(x) -> (sse, ...)``: (the best point, its squared error). It stops
    when its squared errors agree to ``tolerance`` and its points to ``xatol``."""
    from scipy.optimize import minimize

    step = np.where(x0 + steps <= hi, steps, -steps)
    simplex = np.clip(np.vstack([x0] + [x0 + np.eye(len(x0))[i] * step[i] for i in range(len(x0))]), lo, hi)
    r = minimize(lambda x: objective(x)[0], x0, method="Nelder-Mead", bounds=list(zip(lo, hi)),
                 options={"initial_simplex": simplex, "xatol": xatol, "fatol": tolerance,
                          "maxfev": max_trials})
    x = np.clip(r.x, lo, hi)
    return (x, float(r.fun)) if r.fun < f0 else (x0, f0)


def descend_and_align(objective: Objective, x0: np.ndarray, f0: float, steps, lo, hi, max_trials: int,
                      tolerance: float) -> tuple[np.ndarray, float]:
    """For a fast evaluator: the searched values, with the shifts that only turn the
    model's lines (the angle at mid-record), by Levenberg-Marquardt (``descend``); the
    other shifts (a drift of omega, nearly orthogonal to an angle at mid-record) by a
    simplex at those values, in turn until a round gains less than ``tolerance`` (at most
    ALTERNATIONS rounds): (the best point, its squared error)."""
    n = len(x0) - objective.n_shift
    turning = n + np.array(objective.evaluator.turning_shifts(), int)
    bounded = [n + i for i, b in enumerate(objective.evaluator.shift_bounds()) if b > 0]   # a zero bound: nothing to move
    held = np.setdiff1d(bounded, turning)
    x, f = x0, f0
    for _ in range(ALTERNATIONS if len(held) else 1):
        x_new, f_new = descend(objective, x, f, n, turning, steps, lo, hi, max_trials, tolerance)
        if len(held):
            def at_held(values, x_at=x_new):
                full = x_at.copy()
                full[held] = values
                return objective(full)
            values, f_new = refine(at_held, x_new[held], f_new, steps[held], lo[held], hi[held], max_trials, tolerance,
                                   xatol=SHIFT_XATOL)
            x_new = x_new.copy()
            x_new[held] = values
        gain = f - f_new
        if f_new < f:
            x, f = x_new, f_new
        if gain < tolerance:
            break
    return x, f


def descend(objective: Objective, x0: np.ndarray, f0: float, n_searched: int, turning: np.ndarray, steps, lo, hi,
            max_trials: int, tolerance: float) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt from x0 over its first ``n_searched`` values (the searched
    ones) and the shifts at ``turning``, the other shifts held: (the best point, its
    squared error).

    The model's lines are nearly linear in its parameters near the optimum, so Gauss-Newton
    steps on the evaluator's normal equations (those of the linear amplitudes, here with
    the searched values as further unknowns, by differences of DIFFERENCE_STEP of each
    one's simplex step, and the turning shifts, whose columns the evaluator gives exactly)
    converge in a few: each costs the normal equations' models and one trial, where a
    simplex needs hundreds. The linear amplitudes are solved at each trial as before, so
    a step's amplitudes part is only its direction's. Damped (H + lambda diag H) and
    bounded (a value at a bound that the step pushes out is held); stops when a step
    gains, or the normal equations' quadratic promises, less than ``tolerance``, when
    REJECTIONS steps in a row fail, or after ``max_trials`` models."""
    moved = np.concatenate([np.arange(n_searched), turning]).astype(int)
    if not len(moved):            # nothing searched: the trial's linear solve is the whole fit
        return x0, f0
    x = np.clip(x0, lo, hi)
    f, amplitudes = objective(x)
    damping, used = DAMPING, 1
    while used < max_trials:
        # each searched value's difference pointed into the box; a shift's column is per unit
        differences = DIFFERENCE_STEP * np.asarray(steps[:n_searched], float)
        differences = np.where(x[:n_searched] + differences <= hi[:n_searched], differences, -differences)
        H, g = descent_equations(objective, x[:n_searched], amplitudes, differences, len(turning))
        used += n_searched + 2 * len(objective.space.linear) + 1
        unit = np.concatenate([differences, np.ones(len(turning))])
        moved_step = False
        for _ in range(REJECTIONS):
            if used >= max_trials:
                break
            u = damped_step(H, g, damping, x[moved], lo[moved], hi[moved], unit)
            if 2 * g @ u - u @ H @ u < tolerance:     # the quadratic model gains nothing worth a trial
                break
            x_new = x.copy()
            x_new[moved] = np.clip(x[moved] + unit * u[:len(moved)], lo[moved], hi[moved])
            f_new, amplitudes_new = objective(x_new)
            used += 1
            if f_new < f:
                gain, moved_step = f - f_new, True
                x, f, amplitudes = x_new, f_new, amplitudes_new
                damping = max(damping / 3, 1e-9)
                break
            damping *= 4
        if not moved_step or gain < tolerance:
            break
    return x, f


def descent_equations(objective: Objective, x: np.ndarray, amplitudes, differences,
                      n_turning: int) -> tuple[np.ndarray, np.ndarray]:
    """The normal equations at the searched values x (the evaluator aligned as the last
    trial left it) in (the searched values in units of ``differences``, the turning
    shifts in units of their bounds, the linear amplitudes' Re and Im in units of their
    steps)."""
    space, problem = objective.space, objective.problem
    n_searched, n_linear = len(x), 2 * len(objective.space.linear)
    scale = np.repeat(space.steps, 2)
    base = np.zeros(len(space.linear), complex) if amplitudes is None else np.asarray(amplitudes, complex)

    def model(u):
        params = space.params(x + differences * u[:n_searched])
        change = scale * u[n_searched:]
        return problem.machine_with(space.with_amplitudes(params, base + change[0::2] + 1j * change[1::2]))

    n = n_searched + n_linear + n_turning
    equations = objective.evaluator.normal_equations(model, objective.names, n_searched + n_linear, 1.0,
                                                     turning=bool(n_turning))
    if equations is None:
        return np.zeros((n, n)), np.zeros(n)
    H, g = equations
    order = np.r_[np.arange(n_searched), n_searched + n_linear + np.arange(n_turning),
                  n_searched + np.arange(n_linear)]           # searched, turning shifts, amplitudes
    return H[np.ix_(order, order)], g[order]


def damped_step(H, g, damping: float, x, lo, hi, unit) -> np.ndarray:
    """The Levenberg-Marquardt step (H + damping diag H) u = g, equilibrated; of its first
    len(x) unknowns (x + unit u within [lo, hi]) one at a bound that the step would push
    out of the box is held there."""
    n_bounded = len(x)
    free = np.ones(len(g), bool)
    for _ in range(n_bounded + 1):
        u = np.zeros(len(g))
        u[free] = equilibrated_solve(H[np.ix_(free, free)], g[free], damping)
        push = unit * u[:n_bounded]
        out = np.zeros(len(g), bool)
        out[:n_bounded] = ((x <= lo) & (push < 0)) | ((x >= hi) & (push > 0))
        if not np.any(out & free):
            return u
        free &= ~out
    return u


def linear_solve(problem: Problem, evaluator: Evaluator, names, params, space: FitSpace):
    """Least squares over the complex amplitudes that the model is linear in, from the
    evaluator's normal equations in (Re c, Im c): (c, squared error).

    The unknowns are scaled by each one's finite-difference step (the typical size of its
    unit: m for a runout, g mm for an unbalance) and the normal equations equilibrated,
    so that a direction two unknowns share (1X runout and unbalance at one speed) is
    split by the minimum-norm solution instead of by their units."""
    def at(amplitudes):
        return problem.machine_with(space.with_amplitudes(params, amplitudes))

    n = len(space.linear)
    scale = np.repeat(space.steps, 2)    # x = scale * u: u is in steps of each unknown

    def model(u):
        x = scale * u
        return at(x[0::2] + 1j * x[1::2])

    equations = evaluator.normal_equations(model, names, 2 * n, 1.0)
    if equations is None:      # the model cannot run without the amplitudes
        zero = np.zeros(n, complex)
        return zero, float(np.sum(evaluator.sse(at(zero), names)))
    x = scale * equilibrated_solve(*equations)
    c = x[0::2] + 1j * x[1::2]
    return c, float(np.sum(evaluator.sse(at(c), names)))
