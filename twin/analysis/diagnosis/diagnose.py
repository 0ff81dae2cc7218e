"""From a measurement to the missing effect: fit each candidate, judge it, name it.

For every catalogue (or user-registered) effect that the model lacks, the effect's
parameters (and those of the effects it needs) are fitted to the measurement. A
candidate is *significant* when
  - its drop of the squared error beats the chi-square quantile of its parameter
    count at p = 1e-6 in units of the noise variance (it is not fitting noise), and
  - the drop is at least a quarter of the noise power of the record (it matters).
Candidates are ranked by BIC (squared error over noise variance + p ln N). The
verdict grows greedily: the best significant effect, then any other that is still
significant on top of it.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.optimize import minimize
from scipy.stats import chi2

from twin.core.errors import RecordTooShort

from twin.analysis import signals as analysis
from twin.analysis.signals import CHANNELS
from twin.analysis.compare import frequencies, noise_floor
from twin.effects import REGISTRY, Effect, lookup
from twin.analysis.evaluate import HarmonicEvaluator, TimeDomainEvaluator, has_harmonic_form, is_steady

P_FALSE = 1e-6
MATERIAL = 0.25
TIME_DOMAIN_WINDOW_S = 2.0


# parameters of a fit -----------------------------------------------------------------
def fit_variables(effect: str) -> list[tuple[str, str]]:
    """(effect, parameter) pairs a candidate fits: its own and those of the effects it needs."""
    out = []
    for r in lookup(effect).requires:
        if r not in ("amb", "unbalance"):
            out += fit_variables(r)
    out += [(effect, k) for k, p in lookup(effect).params.items() if p.fit]
    return list(dict.fromkeys(out))


def _wrap(effect, key, value):
    p = lookup(effect).params[key]
    return value % p.period if p.angle else value


def normalise(effect_params: dict[str, dict]) -> dict[str, dict]:
    """Canonical values: angles wrapped to their period, runout amplitudes positive."""
    out = {}
    for e, ps in effect_params.items():
        ps = dict(ps)
        for a, psi in lookup(e).complex_pairs:
            if ps.get(a, 0.0) < 0:
                ps[a], ps[psi] = -ps[a], ps.get(psi, 0.0) + math.pi
        out[e] = {k: _wrap(e, k, v) for k, v in ps.items()}
    return out


class Problem:
    """One measurement, one base model; the error of any added effects."""

    def __init__(self, meas, machine, model_names):
        self.meas, self.machine = meas, machine
        self.base = [n for n in model_names if n not in ("amb", "unbalance", "touchdown")]
        self.sig, self.nf = noise_floor(meas)
        self.N = len(meas) if meas.meta.get("mask") is None else int(np.sum(meas.meta["mask"]))
        self.noise_sse = float(self.N * np.sum(self.sig ** 2))
        self.sig2 = self.noise_sse / (4 * self.N)
        self.steady = is_steady(meas)
        self.harm = HarmonicEvaluator(meas) if self.steady else None
        self._td = None
        self.alignment = None

    def evaluator(self, names):
        if self.harm is not None and has_harmonic_form(names):
            return self.harm
        if self._td is None:
            win = TIME_DOMAIN_WINDOW_S if self.steady else None
            self._td = TimeDomainEvaluator(self.meas, window=win)
        return self._td

    def machine_with(self, extra: dict[str, dict]):
        eff = {n: dict(self.machine.effects.get(n, {})) for n in self.base}
        for n, p in self.machine.effects.items():
            if n in ("unbalance",):
                eff[n] = dict(p)
        for n, p in extra.items():
            eff.setdefault(n, {}).update(p)
        return self.machine.with_effects(eff)

    def names_with(self, extra) -> list[str]:
        return list(dict.fromkeys([*self.base, *extra]))

    def sse(self, extra: dict[str, dict], names=None) -> float:
        names = names or self.names_with(extra)
        ev = self.evaluator(names)
        return float(np.sum(ev.sse(self.machine_with(extra), names)))


# fitting -----------------------------------------------------------------------------------
def fit_candidate(pb: Problem, effect: str | None, fixed: dict[str, dict]) -> dict:
    """Fit ``effect`` on top of the base model plus ``fixed`` (already chosen effects).

    The parameters of the effects already in the model (and of ``fixed``) are fitted
    with it, from their present values, so that an effect fitted earlier without this
    one can settle. ``effect=None`` refits the model as it is (the fair baseline)."""
    own = fit_variables(effect) if effect is not None else []
    refit = [v for e in [*pb.base, *fixed] for v in fit_variables(e) if v not in own]
    vars_ = list(dict.fromkeys([*refit, *own]))
    names = pb.names_with([*fixed, *[e for e, _ in vars_]])
    ev = pb.evaluator(names)
    pairs = {(e, a): psi for e, _ in vars_ for a, psi in lookup(e).complex_pairs}
    linear = [(e, k) for (e, k) in vars_ if (e, k) in pairs]
    lin_angles = {(e, pairs[(e, a)]) for (e, a) in linear}
    nonlin = [(e, k) for (e, k) in vars_ if (e, k) not in linear and (e, k) not in lin_angles]
    fixed = {**{e: dict(pb.machine.effects.get(e, {})) for e in pb.base}, **fixed}

    def params_of(x, lin=None):
        out = {e: dict(p) for e, p in fixed.items()}
        for (e, k), v in zip(nonlin, x):
            out.setdefault(e, {})[k] = float(v)
        for (e, a) in linear:
            out.setdefault(e, {})
        if lin is not None:
            for ((e, a), c) in zip(linear, lin):
                out[e][a], out[e][pairs[(e, a)]] = float(abs(c)), float(np.angle(c))
        return out

    nuis = 2 if isinstance(ev, HarmonicEvaluator) else 0   # the rotor-angle alignment

    def objective(x):
        if nuis:
            ev.set_shift(x[len(x) - nuis:])
            x = x[:len(x) - nuis]
        p = params_of(x)
        if linear:
            c, sse = _linear_solve(pb, ev, names, p, linear, pairs)
            return sse, c
        return float(np.sum(ev.sse(pb.machine_with(p), names))), None

    start = [np.concatenate([x, np.zeros(nuis)]) for x in _starts(pb, nonlin, fixed, set(refit))]
    if nonlin or nuis:
        scored = sorted(((objective(x)[0], tuple(x)) for x in start), key=lambda s: s[0])
        best_x, best_f = np.array(scored[0][1]), scored[0][0]
        steps = np.array([lookup(e).params[k].step for e, k in nonlin] + [0.3] * nuis)
        lo = np.array([lookup(e).params[k].lo for e, k in nonlin] + [-1.0] * nuis)
        hi = np.array([lookup(e).params[k].hi for e, k in nonlin] + [1.0] * nuis)
        n_refine = 2 if isinstance(ev, HarmonicEvaluator) else 1
        for f0, x0 in scored[:n_refine]:
            x0 = np.array(x0)
            simplex = np.vstack([x0] + [x0 + np.eye(len(x0))[i] * steps[i] for i in range(len(x0))])
            simplex = np.clip(simplex, lo, hi)
            r = minimize(lambda x: objective(np.clip(x, lo, hi))[0], x0, method="Nelder-Mead",
                         options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-9 * max(f0, 1e-30),
                                  "maxfev": 600 if isinstance(ev, HarmonicEvaluator) else 40})
            if r.fun < best_f:
                best_x, best_f = np.clip(r.x, lo, hi), r.fun
    else:
        best_x = np.zeros(0)
    best_f, lin = objective(best_x)
    fitted = normalise(params_of(best_x[:len(best_x) - nuis], lin))
    mine = dict.fromkeys(e for e, _ in own)
    return {"effect": effect, "fitted": {e: fitted[e] for e in mine},
            "all": fitted, "sse": best_f, "n_params": len(own), "names": names,
            "engine": ev.kind, "shift": tuple(best_x[len(best_x) - nuis:]) if nuis else None}


def _starts(pb: Problem, nonlin, fixed, refit):
    """Starting points: for a new effect its grid (or default); for a refitted one its value."""
    grids = []
    for e, k in nonlin:
        p = lookup(e).params[k]
        cur = fixed.get(e, {}).get(k)
        if (e, k) in refit:
            g = (cur if cur is not None else p.default,)
        else:
            g = lookup(e).fit_grid.get(k) or (p.default,)
            if cur is not None:
                g = (cur, *g)
        grids.append(tuple(dict.fromkeys(g)))
    return [np.array(x, float) for x in itertools.product(*grids)] if grids else [np.zeros(0)]


def _linear_solve(pb, ev, names, params, linear, pairs):
    """Least squares over complex amplitudes c = a e^{j psi} that the model is linear in."""
    def at(cvals):
        p = {e: dict(v) for e, v in params.items()}
        for (e, a), c in zip(linear, cvals):
            p[e][a], p[e][pairs[(e, a)]] = abs(c), float(np.angle(c))
        return pb.machine_with(p)

    unit = 1e-6
    zero = np.zeros(len(linear), complex)
    if isinstance(ev, HarmonicEvaluator):
        Y0 = ev.coefficients(ev.steady_state(at(zero), names))
        cols = []
        for i in range(len(linear)):
            for u in (unit, 1j * unit):
                c = zero.copy()
                c[i] = u
                cols.append((ev.coefficients(ev.steady_state(at(c), names)) - Y0) / unit)
        # SSE(x) = m2 - 2 Re(B^H Y) + Y^H G Y, Y = Y0 + sum x_i D_i: normal equations
        R = ev.B - ev.G @ Y0
        H = np.array([[np.real(np.sum(np.conj(Di) * (ev.G @ Dj))) for Dj in cols] for Di in cols])
        g = np.array([np.real(np.sum(np.conj(Di) * R)) for Di in cols])
    else:
        from twin.sim.engine import SimulationError
        try:
            y0 = ev.signals(at(zero), names)
        except SimulationError:
            return zero, float(np.sum(ev.sse(at(zero), names)))
        cols = []
        for i in range(len(linear)):
            for u in (unit, 1j * unit):
                c = zero.copy()
                c[i] = u
                cols.append((ev.signals(at(c), names) - y0) / unit)
        m = ev.meas.displacements()
        dm = lambda a: a - a.mean(axis=-1, keepdims=True)
        r = dm(m) - dm(y0)
        D = [dm(ci) for ci in cols]
        H = np.array([[np.sum(Di * Dj) for Dj in D] for Di in D])
        g = np.array([np.sum(Di * r) for Di in D])
    x = np.linalg.lstsq(H, g, rcond=None)[0]
    c = x[0::2] + 1j * x[1::2]
    sse = float(np.sum(ev.sse(at(c), names)))
    return c, sse


# judging -------------------------------------------------------------------------------------
def judge(pb, sse0: float, cand: dict) -> dict:
    """Significance and rank (BIC change per sample, lower is better) of a fitted candidate."""
    p = cand["n_params"]
    drop = sse0 - cand["sse"]
    stat = drop / pb.sig2
    cand["significant"] = bool(stat > chi2.isf(P_FALSE, p) and drop > MATERIAL * pb.noise_sse)
    cand["score"] = (-stat + p * math.log(4 * pb.N)) / (4 * pb.N)
    return cand


def evidence(pb: Problem, base_extra: dict, cand: dict) -> str:
    """The lines the effect changes most, in words."""
    cls = lookup(cand["effect"])
    what = cls.signature or (cls.__doc__ or cand["effect"]).strip().splitlines()[0]
    f_rot, f_slip = frequencies(pb.meas)
    ev = pb.evaluator(cand["names"])
    if isinstance(ev, HarmonicEvaluator):
        if cand.get("shift") is not None:
            ev.set_shift(cand["shift"])
        Yb = ev.coefficients(ev.steady_state(pb.machine_with(base_extra), pb.names_with(base_extra)))
        Yc = ev.coefficients(ev.steady_state(pb.machine_with(cand["all"]), cand["names"]))
        dY = Yc - Yb
        z = np.abs(np.column_stack([dY[:, 0] + 1j * dY[:, 1], dY[:, 2] + 1j * dY[:, 3]])).max(axis=1)
        order = np.argsort(-z)
        lines = []
        for i in order[:6]:
            fr = ev.nu[i] / (2 * np.pi)
            if z[i] < 0.1 * z[order[0]] or z[i] < 1e-9:
                break
            lab = analysis.label_frequency(fr, f_rot, f_slip, 0.01) or f"{fr:.3f} Hz"
            if lab not in [l for l, _ in lines]:
                lines.append((lab, z[i]))
        parts = [f"{lab} ({amp * 1e6:.2f} um)" for lab, amp in lines[:3]]
        beat = any(l.startswith(("f + f_slip", "-(f + f_slip)")) for l, _ in lines[:3])
        s = "changes the lines at " + ", ".join(parts) if parts else "changes nothing measurable"
        if beat:
            s = (f"a line at f + f_slip ({f_rot + f_slip:.3f} Hz) and a beat at f_slip ({f_slip:.4f} Hz); " + s)
        if any(l.startswith("-1X") for l, _ in lines[:3]) and not beat:
            s = "a backward -1X line (elliptic orbits, x and y 1X unequal); " + s
        if any(l in ("2X", "3X", "-2X", "-3X") for l, _ in lines[:3]) and cand["effect"] == "runout":
            s = "lines at 2X and 3X locked to the keyphasor; " + s
        return f"{s}: {what}"
    return f"fitted by MuJoCo runs over {pb.evaluator(cand['names']).meas.duration:.1f} s: {what}"


def unexplained_lines(pb: Problem, model_sig: np.ndarray, n: int = 8) -> list[dict]:
    """Residual lines above the noise that the final model leaves, per channel."""
    r = analysis.residual(pb.meas.displacements(), model_sig, pb.meas.meta.get("mask"))
    fs = pb.meas.fs
    N = r.shape[1]
    w = np.hanning(N)
    nfft = int(2 ** np.ceil(np.log2(N * 2)))
    f = np.fft.rfftfreq(nfft, 1 / fs)
    A = 2 * np.abs(np.fft.rfft(r * w, nfft, axis=1)) / np.sum(w)
    noise_line = 2 * pb.sig[:, None] * np.sqrt(np.sum(w ** 2)) / np.sum(w)
    thr = np.maximum(8 * noise_line, 0.5 * pb.sig[:, None])
    f_rot, f_slip = frequencies(pb.meas)
    found = []
    res = 2 * fs / nfft * 4
    for c in range(4):
        a = A[c]
        pk = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > thr[c, 0]))[0] + 1
        for i in pk[np.argsort(-a[pk])][:n]:
            found.append((float(f[i]), float(a[i]), CHANNELS[c]))
    out = []
    for fr, amp, ch in sorted(found, key=lambda x: -x[1]):
        for o in out:
            if abs(o["frequency_hz"] - fr) < res:
                if ch not in o["channels"]:
                    o["channels"].append(ch)
                break
        else:
            out.append({"frequency_hz": fr, "amplitude_m": amp, "channels": [ch],
                        "label": analysis.label_frequency(fr, f_rot, f_slip, res)})
    return out[:n]


# the whole diagnosis ---------------------------------------------------------------------------
def candidates_for(model_names) -> list[str]:
    have = set(model_names) | {"amb", "unbalance"}
    return [n for n, cls in REGISTRY.items() if n not in have and cls.kind != "contact"
            and any(p.fit for p in cls.params.values())]


def _long_enough(meas, cands):
    """Split candidates into those the record can hold and those it cannot (with why)."""
    f_rot, f_slip = frequencies(meas)
    T = meas.duration
    keep, skipped = [], []
    for c in cands:
        need = lookup(c).min_record_s(f_rot, f_slip)
        if T >= need:
            keep.append(c)
        else:
            skipped.append({"effect": c, "needs_s": need,
                            "why": f"the record ({T:.1f} s) is shorter than {c} needs ({need:.1f} s"
                                   + (f", one beat period 1/f_slip at f_slip = {f_slip:.4f} Hz)"
                                      if lookup(c).min_record_s is not Effect.min_record_s else ")")})
    if cands and not keep:
        need = min(sk["needs_s"] for sk in skipped)
        each = ", ".join(f"{sk['effect']} {sk['needs_s']:.1f} s" for sk in skipped)
        raise RecordTooShort(f"{meas.meta.get('source', 'record')}: the record lasts {T:.2f} s, too short to fit "
                             f"any effect; it needs at least {need:.2f} s ({each})")
    return keep, skipped


def diagnose(meas, machine, model_names=None, max_effects: int = 3, progress=None) -> dict:
    model_names = list(machine.effects) if model_names is None else list(model_names)
    model_names = [n for n in model_names if n not in ("amb", "unbalance")]
    pb = Problem(meas, machine, model_names)
    say = progress or (lambda s: None)
    base_fit = fit_candidate(pb, None, {})
    sse_base = base_fit["sse"]
    sse_given = _given_sse(pb)
    mm = pb.harm.mm if pb.harm is not None else float(np.sum(analysis.residual(
        meas.displacements(), np.zeros((4, len(meas))), meas.meta.get("mask")) ** 2))
    cands, skipped = _long_enough(meas, candidates_for(model_names))
    best_shift = base_fit["shift"]
    chosen: dict[str, dict] = {}
    verdict, first_round, sse_now, applied, notes = [], [], sse_base, None, []
    td_base: dict = {}
    for rnd in range(max_effects):
        results = []
        for c in cands:
            if c in verdict or c in chosen:     # already in the model (chosen, or needed by a chosen one)
                continue
            say(f"fitting {c}" + (f" on top of {', '.join(verdict)}" if verdict else ""))
            r = fit_candidate(pb, c, chosen)
            base_sse, judge_pb, r_mm = sse_now, pb, mm
            if r["engine"] == "mujoco" and pb.harm is not None:
                # judged on the same stretch of record as its fit
                key = tuple(sorted(chosen))
                if key not in td_base:
                    td_base[key] = float(np.sum(pb._td.sse(pb.machine_with(chosen), pb.names_with(chosen))))
                base_sse, judge_pb, r_mm = td_base[key], _scaled(pb), pb._td.mm
            judge(judge_pb, base_sse, r)
            r["nrmse"] = math.sqrt(max(r["sse"], 0) / r_mm)
            r["evidence"] = evidence(pb, chosen, r)
            results.append(r)
        results.sort(key=lambda r: r["score"])
        if rnd == 0:
            first_round = results
            cands = [r["effect"] for r in results if r["significant"]]
        sig = [r for r in results if r["significant"]]
        if not sig:
            break
        best = sig[0]
        verdict.append(best["effect"])
        chosen = {**chosen, **best["all"]}
        best_shift = best["shift"]
        sse_now = pb.sse(chosen) if best["engine"] == "mujoco" and pb.harm is not None else best["sse"]
        if best["engine"] == "harmonic":
            # polish: refit everything chosen jointly from here, before judging the next effect
            pol = fit_candidate(pb, None, chosen)
            if pol["sse"] < best["sse"]:
                chosen = {**chosen, **pol["all"]}
                best_shift, sse_now = pol["shift"], pol["sse"]
                best.update(sse=pol["sse"], shift=pol["shift"], all={**best["all"], **pol["all"]},
                            fitted={e: pol["all"][e] for e in best["fitted"]},
                            nrmse=math.sqrt(max(pol["sse"], 0) / mm))
        if rnd == 0:
            applied = best["all"]   # what --apply writes: the best effect and the model's refits
        if best["engine"] == "mujoco":
            notes.append(f"{best['effect']} has no harmonic form: no further effects were searched on top "
                         "of it (each would need MuJoCo runs)")
            break
    final_names = pb.names_with(chosen)
    ev = pb.evaluator(final_names)
    if isinstance(ev, HarmonicEvaluator) and best_shift is not None:
        ev.set_shift(best_shift)
        pb.alignment = ev.alignment()
    if ev is pb._td and pb.harm is not None:   # the time-domain fit saw a stretch: run the whole record
        ev = TimeDomainEvaluator(meas)
    model_sig = ev.signals(pb.machine_with(chosen), final_names)
    unexplained = unexplained_lines(pb, model_sig)
    report = {
        "measurement": meas.meta.get("source"),
        "model_effects": ["amb", "unbalance", *model_names],
        "masked_samples": int(meas.meta.get("masked_samples", 0)),
        "nrmse": math.sqrt(max(sse_given, 0) / mm),
        "noise_floor_nrmse": pb.nf,
        "candidates": [_public(r) for r in first_round],
        "unexplained": [{k: v for k, v in u.items() if k != "label"} | ({"label": u["label"]} if u["label"] else {})
                        for u in unexplained],
        "verdict": verdict,
        "nrmse_after": math.sqrt(max(sse_now, 0) / mm),
        "fitted": chosen,
        "engine": "harmonic" if pb.harm is not None else "mujoco",
        "angle_alignment": pb.alignment,
        "applied": applied,
        "notes": notes,
        "skipped": skipped,
    }
    report["_problem"] = pb
    report["_results"] = first_round
    report["_base_shift"] = base_fit["shift"]
    return report


def variant_signals(meas, report) -> list[tuple[str, np.ndarray]]:
    """Model signals (4, N) of each variant: the baseline, then each candidate as fitted."""
    pb = report["_problem"]
    out = []
    ev = pb.evaluator(pb.names_with({}))
    if isinstance(ev, HarmonicEvaluator) and report["_base_shift"] is not None:
        ev.set_shift(report["_base_shift"])
    out.append(("baseline", ev.signals(pb.machine_with({}), pb.names_with({}))))
    for r in report["_results"]:
        if r["engine"] == "harmonic":
            pb.harm.set_shift(r["shift"])
            sig = pb.harm.signals(pb.machine_with(r["all"]), r["names"])
        else:
            sig = TimeDomainEvaluator(meas).signals(pb.machine_with(r["all"]), r["names"])
        out.append((r["effect"], sig))
    return out


def _given_sse(pb: Problem) -> float:
    """The model exactly as given (only the rotor-angle alignment fitted)."""
    names = pb.names_with({})
    ev = pb.evaluator(names)
    machine = pb.machine_with({})
    if isinstance(ev, HarmonicEvaluator):
        ev.align(machine, names)
    return float(np.sum(ev.sse(machine, names)))


class _scaled:
    """The noise statistics of a Problem, for the shorter stretch a time-domain fit uses."""

    def __init__(self, pb: Problem):
        self.N = len(pb._td.meas)
        self.sig2 = pb.sig2
        self.noise_sse = pb.noise_sse * self.N / pb.N


def _public(r: dict) -> dict:
    own = r["fitted"].get(r["effect"], {})
    out = {"effect": r["effect"], "params": own, "nrmse": r["nrmse"], "significant": r["significant"],
           "evidence": r["evidence"], "n_params": r["n_params"]}
    others = {e: p for e, p in r["fitted"].items() if e != r["effect"]}
    if others:
        out["with"] = others
    return out


def applied_machine(report: dict, machine):
    """The machine file with the best significant effect added and fitted."""
    if not report["verdict"]:
        return None
    eff = {n: dict(p) for n, p in machine.effects.items()}
    for e, p in report["applied"].items():   # the best effect, and the model's refitted ones
        eff.setdefault(e, {}).update(p)
    return machine.with_effects(eff)


def format_report(rep: dict) -> str:
    L = [f"measurement   {rep['measurement']}",
         f"model         {' + '.join(rep['model_effects'])}",
         f"NRMSE         {rep['nrmse']:.4f}   noise floor {rep['noise_floor_nrmse']:.4f}"
         + (f"   {rep['masked_samples']} samples masked" if rep.get("masked_samples") else ""),
         "",
         f"{'candidate':<12} {'NRMSE':>8}  {'signif.':<7}  parameters",
         ]
    for c in rep["candidates"]:
        ps = ", ".join(f"{k}={_fmt(v)}" for k, v in c["params"].items() if not _tiny_runout(k, v, c))
        if c.get("with"):
            ps += "; with " + "; ".join(f"{e}: " + ", ".join(f"{k}={_fmt(v)}" for k, v in p.items())
                                         for e, p in c["with"].items())
        L.append(f"{c['effect']:<12} {c['nrmse']:8.4f}  {'yes' if c['significant'] else 'no':<7}  {ps}")
    L.append("")
    if rep["verdict"]:
        best = next(c for c in rep["candidates"] if c["effect"] == rep["verdict"][0])
        L.append(f"verdict       {', '.join(rep['verdict'])}   (NRMSE {rep['nrmse']:.4f} -> {rep['nrmse_after']:.4f})")
        L.append(f"evidence      {best['evidence']}")
    else:
        L.append("verdict       nothing significant is missing: the model explains the record down to the noise"
                 if rep["nrmse"] < 2 * rep["noise_floor_nrmse"] else
                 "verdict       no catalogue effect explains the residual")
    for sk in rep.get("skipped", []):
        L.append(f"not fitted    {sk['effect']}: {sk['why']}")
    if rep["unexplained"]:
        L.append("unexplained   " + "; ".join(
            f"{u['frequency_hz']:.3f} Hz {u['amplitude_m'] * 1e6:.2f} um ({','.join(u['channels'])})"
            + (f" [{u['label']}]" if u.get("label") else "") for u in rep["unexplained"][:5]))
    return "\n".join(L)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _tiny_runout(k, v, c):
    """Runout phases stay out of the terminal table (the JSON keeps them)."""
    return c["effect"] == "runout" and k.startswith("psi")
