"""The whole diagnosis: a fair baseline, then a greedy search over the candidates.

Each round fits every candidate still out of the model on top of the effects chosen so
far, judges and ranks them; the best significant one joins the model and everything
chosen is refitted jointly (polished) before the next round. The first round is the
table of the report; later rounds only try the effects significant in the first.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from twin.analysis import signals as analysis
from twin.analysis.diagnosis.axes import axes_doubt
from twin.analysis.diagnosis.evidence import BALANCE, PROBE_TRACK, alternatives, evidence, speeds_held, unexplained_in
from twin.analysis.diagnosis.fitting import Fit, fit_candidate
from twin.analysis.diagnosis.judging import contained, judge, nested, ranked, tied
from twin.analysis.diagnosis.problem import Held, JointProblem, Problem, candidates_for, long_enough
from twin.analysis.diagnosis.report import Candidate, Diagnosis, RecordFit, Variant
from twin.analysis.diagnosis.separability import equal_rivals, inseparable
from twin.analysis.modes import mode_near, rung_mode_words
from twin.core.threads import one_blas_thread
from twin.effects import ALWAYS_ON, lookup


def diagnose(meas, machine, model_names=None, max_effects: int = 3, progress=None,
             ramp_windows: bool = True) -> Diagnosis:
    """Find, name and fit the effects the model lacks in the record ``meas``
    (``model_names``: the model's effects, by default the machine's).
    ``ramp_windows``: fit a ramp slow against the modes' damping on quasi-steady windows
    (twin.analysis.ramp_evaluator), checked at the end by MuJoCo runs; False: fit it by
    MuJoCo runs (a ramp fast against the damping is fitted so either way)."""
    return diagnose_records([meas], machine, model_names, max_effects, progress, ramp_windows)


@one_blas_thread
def diagnose_records(records, machine, model_names=None, max_effects: int = 3, progress=None,
                     ramp_windows: bool = True) -> Diagnosis:
    """As ``diagnose``, for several records of the machine (at several speeds, a slow
    roll, ramps) fitted together: one set of effect parameters, each record with its own
    alignment, probe offsets and slip."""
    records = list(records)
    model_names = list(machine.effects) if model_names is None else list(model_names)
    model_names = [n for n in model_names if n not in ALWAYS_ON]
    problem = (Problem(records[0], machine, model_names, ramp_windows) if len(records) == 1
               else JointProblem(records, machine, model_names, ramp_windows))
    baseline = fit_candidate(problem, None, {})
    sse_given = given_sse(problem)
    given_per_record = record_sse(problem, problem.machine_with({}), problem.names_with({}))
    longest = max(records, key=lambda m: m.duration)
    candidates, skipped = long_enough(longest, candidates_for(model_names))
    found = search(problem, baseline, candidates, max_effects, progress or (lambda s: None))
    final = Variant("final", problem.machine_with(found.chosen), problem.names_with(found.chosen), found.shift)
    final_signals = problem.signals(final.machine, final.names, final.shift)
    angle_alignment = problem.whole_record(final.names).alignment()
    white, left = residual_whiteness(problem, final_signals)
    power = problem.measured_power
    joint = len(records) > 1
    doubt = axes_doubt(records, machine)
    unexplained = unexplained_in(problem.parts, final_signals, joint=joint,
                                 fitted=[*model_names, *candidates])
    lines_left, left_in = shaft_lines_left(unexplained, len(records))
    nrmse_after = math.sqrt(max(found.sse, 0) / power)
    complete = not lines_left and (white or nrmse_after <= PARTIAL_RATIO * problem.noise_floor_nrmse)
    return Diagnosis(
        measurement=[m.meta.get("source") for m in records] if joint else records[0].meta.get("source"),
        model_effects=[*ALWAYS_ON, *model_names],
        masked_samples=sum(int(m.meta.get("masked_samples", 0)) for m in records),
        nrmse=math.sqrt(max(sse_given, 0) / power),
        noise_floor_nrmse=problem.noise_floor_nrmse,
        candidates=found.first_round,
        unexplained=unexplained,
        verdict=found.verdict,
        nrmse_after=nrmse_after,
        fitted=found.chosen,
        engine=problem.engine,
        angle_alignment=angle_alignment,
        applied=found.applied,
        axes_doubt=doubt,
        notes=[*([doubt] if doubt else []), *found.notes,
               *alternatives(problem, found.verdict, found.chosen, found.sse, found.shift, found.first_round),
               *inseparable(problem, found.verdict, found.chosen, found.shift, found.first_round),
               *untested(skipped, found.verdict)],
        skipped=skipped,
        residual_white=white,
        residual_left=left,
        variants=[] if joint else variants(problem, baseline, found.first_round),
        evaluators=None if joint else problem.evaluators,
        records=(record_fits(problem, given_per_record, record_sse(problem, final.machine, final.names, final.shift))
                 if joint else []),
        nrmse_by_runs=checked_by_runs(problem, final.machine, final.names, final.shift),
        explained_equally_by=[c.effect for c in equal_rivals(problem, found.verdict, found.first_round)],
        verdict_complete=complete,
        excess_explained=excess_explained(sse_given, found.sse, problem.noise_floor_nrmse ** 2 * power),
        left_lines=lines_left, left_in=left_in, all_tested=not skipped)


#: a verdict is complete when it leaves no shaft line and its error within this ratio of the
#: noise floor (or a white residual)
PARTIAL_RATIO = 1.25
#: the unexplained lines' labels that are lines of the shaft (what the catalogue's effects place)
SHAFT_LINE_KINDS = ("order", "sideband")


def shaft_lines_left(unexplained, n_records: int) -> tuple[list[str], str]:
    """(the labels of the shaft's lines the final model leaves, where they show in words)."""
    left = [u for u in unexplained if u.kind in SHAFT_LINE_KINDS or (u.kind is None and u.label)]
    labels = list(dict.fromkeys((u.order if u.kind == "order" and u.order else u.label or u.order)
                                or f"{u.frequency_hz:.2f} Hz" for u in left))
    records = {u.record for u in left}
    if n_records == 1:
        where = "the record"
    elif len(records) == n_records:
        where = "both records" if n_records == 2 else f"all {NUMBERS.get(n_records, n_records)} records"
    else:
        where = f"{len(records)} of {n_records} records"
    return labels, where


NUMBERS = {3: "three", 4: "four", 5: "five"}


def excess_explained(sse_given: float, sse_after: float, sse_floor: float) -> float | None:
    """The share of the error above the floor (squared) that the verdict removes; None
    when the model as given is already at the floor."""
    excess = sse_given - sse_floor
    if excess <= 0:
        return None
    return float(min(max((sse_given - sse_after) / excess, 0.0), 1.0))


def untested(skipped, verdict: list[str]) -> list[str]:
    """Notes on the effects the records are too short to test: the verdict (or its
    absence) holds only for the effects that were fitted."""
    if not skipped:
        return []
    names = ", ".join(s.effect for s in skipped)
    need = max(s.needs_s for s in skipped)
    if verdict:
        return [f"not tested: {names} (the record is too short for them). They change lines a record this "
                f"short cannot tell from those of {', '.join(verdict)}, so the verdict holds only if they are absent "
                f"or already modelled; a record of at least {need:.1f} s would test them"]
    return [f"not tested: {names} (the record is too short for them): nothing significant is missing among the "
            f"effects that were fitted; a record of at least {need:.1f} s would test the others"]


def checked_by_runs(problem, machine, names, shift) -> float | None:
    """The final model's NRMSE by MuJoCo runs over the records fitted on quasi-steady
    windows (ramps); None when none was. Each is one run from the windows' alignment
    (``shift``, the final model's), whose squared error is already the best over the
    alignment near it (the run's signals linearised in the shifts,
    TimeDomainEvaluator.sse): the windows leave the angle within a small share of the
    keyphasor's bounds."""
    sse, power = 0.0, 0.0
    for part, own in zip(problem.parts, problem.split(names, shift)):
        runs = part.evaluators.check_by_runs()
        if runs is not None:
            windows = part.evaluator(names)
            windows.set_shift(own)
            runs.start_at(windows.alignment())
            sse += float(np.sum(runs.sse(machine, names)))
            power += runs.measured_power
    return math.sqrt(max(sse, 0.0) / power) if power else None


def given_sse(problem) -> float:
    """The squared error of the model exactly as given (only the rotor-angle alignment fitted)."""
    names = problem.names_with({})
    evaluator = problem.evaluator(names)
    machine = problem.machine_with({})
    evaluator.align(machine, names)
    return float(np.sum(evaluator.sse(machine, names)))


def record_sse(problem, machine, names, shift=None) -> list[float]:
    """Each record's own squared error over all of it, m^2, at the alignment ``shift``
    (None: as the last fit or align left it)."""
    out = []
    for part, s in zip(problem.parts, problem.split(names, shift) if shift is not None else [None] * len(problem.parts)):
        evaluator = part.whole_record(names)
        if s is not None:
            evaluator.set_shift(s)
        out.append(float(np.sum(evaluator.sse(machine, names))))
    return out


def record_fits(problem, before: list[float], after: list[float]) -> list[RecordFit]:
    """Per record: its speed range, its NRMSE with the model as given and as diagnosed, its noise floor."""
    return [RecordFit(measurement=part.meas.meta.get("source"),
                      rpm_min=float(np.min(part.meas["speed_rpm"])), rpm_max=float(np.max(part.meas["speed_rpm"])),
                      nrmse=math.sqrt(max(b, 0) / part.measured_power),
                      nrmse_after=math.sqrt(max(a, 0) / part.measured_power),
                      noise_floor_nrmse=part.noise_floor_nrmse)
            for part, b, a in zip(problem.parts, before, after)]


def residual_whiteness(problem, final_signals: list[np.ndarray]) -> tuple[bool, str]:
    """Whether every record's residual is white, and what is left where it is not."""
    verdicts = [analysis.whiteness(analysis.residual(part.meas.displacements(), signals, part.meas.mask), part.meas.fs,
                                   name_line=rung_mode_namer(part))
                for part, signals in zip(problem.parts, final_signals)]
    if len(verdicts) == 1:
        return verdicts[0]
    left = [f"{part.meas.meta.get('source')}: {why}" for part, (white, why) in zip(problem.parts, verdicts) if not white]
    return not left, "; ".join(left)


def rung_mode_namer(part):
    """A function naming a residual's line at f Hz the rotor's mode rung by broadband
    forces when the model (the record's machine and effects, its mean speed) has a mode there."""
    rpm = float(np.mean(part.meas["speed_rpm"]))

    def name(freq_hz: float) -> str | None:
        mode = mode_near(part.machine, part.base, rpm, freq_hz)
        return rung_mode_words(mode) if mode is not None else None

    return name


def variants(problem: Problem, baseline: Fit, candidates: list[Candidate]) -> list[Variant]:
    """The model as given with the baseline's alignment, then each candidate as fitted."""
    return [Variant("baseline", problem.machine_with({}), problem.names_with({}), baseline.shift),
            *[Variant(c.effect, problem.machine_with(c.fit.params), c.fit.names, c.fit.shift) for c in candidates]]


# the greedy search ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Found:
    """What the search found."""
    verdict: list[str]                 # the chosen effects, in order
    chosen: dict[str, dict]            # their parameters, and the model's refitted ones
    sse: float                         # squared error of the model with them
    shift: tuple[float, ...]           # its alignment
    first_round: list[Candidate]       # every candidate on top of the model alone, best first
    applied: dict[str, dict] | None    # the first round's best, polished, with the model's refits
    notes: list[str]
    frozen: frozenset = frozenset()    # (effect, parameter) pairs the verdict leaves at zero
    #: the models the search fitted on the way, by the set of their added effects (the
    #: baseline's, then each round's): a reduction of the verdict to one of them needs no refit
    fitted_models: dict = field(default_factory=dict)


def search(problem: Problem, baseline: Fit, candidates: list[str], max_effects: int, say) -> Found:
    """Grow the verdict greedily: each round's best significant candidate (or a simpler one
    that explains the record as well) joins the model; then every effect the final model
    does not need is taken out (``pruned``). The first round's table flags the claims, the
    effects of the verdict: an effect that merely overlaps a true one is not claimed. The
    tests first read the noise where each line sits in the baseline's residual."""
    problem.hear_model(problem.machine_with({}), baseline.names, baseline.shift)
    verdict: list[str] = []
    chosen: dict[str, dict] = {}
    sse, shift = baseline.sse, baseline.shift
    first_round: list[Candidate] = []
    applied, notes = None, []
    models: dict = {}
    for round_ in range(max_effects):
        todo = [c for c in candidates if c not in verdict and c not in chosen]   # not yet in the model
        results = fit_round(problem, todo, chosen, verdict, shift, say)
        if round_ == 0:
            first_round = results
            # later rounds try the effects significant in the first, or all of them when the
            # first named the balance state: an effect hidden by a wrong balance state (its
            # fit on top of it raises the error) shows once the balance is fitted
            if not (results and results[0].significant and results[0].effect in ALWAYS_ON):
                candidates = [r.effect for r in results if r.significant]
        significant = [r for r in results if r.significant]
        if not significant:
            break
        best = simplest_equal(problem, significant)
        results = [best, *[r for r in results if r is not best]]
        if round_ == 0:
            first_round = results
        if verdict:
            cancelling = cancels(problem, best, chosen, verdict)
            if cancelling:
                notes.append(cancelling)
                break
        verdict.append(best.effect)
        models[frozenset(chosen)] = Fit(None, {}, dict(chosen), sse, 0, problem.names_with(chosen), tuple(shift))
        best, chosen, shift, sse = adopt(problem, best, chosen)
        if round_ == 0:
            first_round = [best if r.effect == best.effect else r for r in first_round]
            applied = best.fit.params
        if not problem.evaluator(best.fit.names).fast:
            notes.append(f"{best.effect} has no harmonic form: no further effects were searched on top "
                         "of it (each would need MuJoCo runs)")
            break
    first_round = [replace(r, significant=r.effect in verdict) for r in first_round]
    found = Found(verdict, chosen, sse, shift, first_round, applied, notes, fitted_models=models)
    if verdict and problem.evaluator(problem.names_with(chosen)).fast:
        return pruned(problem, found)
    return found


def simplest_equal(problem, significant: list[Candidate]) -> Candidate:
    """The round's best significant candidate, or the one with the fewest parameters that
    explains the record as well: their statistics differ by less than the test's threshold
    for the parameters the best adds (a tie goes to the simpler effect: the runout's 2X
    and 3X terms that fit noise do not make it the balance state's better at one speed)."""
    best = significant[0]
    for c in sorted(significant[1:], key=lambda c: c.fit.n_params):
        if c.fit.n_params >= best.fit.n_params:
            break
        if tied(best, c, best.fit.n_params - c.fit.n_params):
            return c
    return best


def swapped(problem, first_round, verdict, chosen, sse, shift, notes):
    """The verdict with each effect exchanged for a simpler first-round candidate (fewer
    parameters of its own, not nested with it, significant in its round) wherever, with the rest of the verdict
    fitted, the effect does not beat the simpler one by the test with the parameters it
    adds: what made it the better in its round (a missing effect's lines near its own) is
    now in the model. (verdict, chosen, sse, shift)."""
    for effect in list(verdict):
        rivals = sorted((c for c in first_round if c.effect not in verdict and own_params(c.effect) < own_params(effect)
                         and c.test is not None and c.test.significant
                         and effect not in contained(c.effect) and c.effect not in contained(effect)),
                        key=lambda c: own_params(c.effect))
        others = {e: p for e, p in chosen.items() if e != effect}
        full = problem.held(chosen, shift)
        for rival in rivals:
            fit = fit_candidate(problem, rival.effect, others)
            more = own_params(effect) - own_params(rival.effect)
            test = against_reduced(problem, full, fit, more)
            if test.significant:
                continue
            notes.append(f"{rival.effect} in place of {effect}: with the rest of the verdict fitted, {effect} does not "
                         f"beat it (statistic {test.statistic:.3g} against {test.threshold:.3g}, {more} more parameters)")
            verdict = [rival.effect if e == effect else e for e in verdict]
            chosen, sse, shift = {**others, **fit.params}, fit.sse, fit.shift
            break
    return verdict, chosen, sse, shift


def as_claimed(candidate: Candidate, chosen: dict, nrmse: float, test) -> Candidate:
    """A verdict's effect as the final model holds it: its jointly fitted values, the final
    model's NRMSE, and its test on top of the rest of the verdict."""
    fitted = {e: dict(chosen[e]) for e in candidate.fit.fitted if e in chosen}
    return replace(candidate, fit=replace(candidate.fit, fitted=fitted), nrmse=nrmse, significant=True, claim=test)


def own_params(effect: str) -> int:
    """The parameters an effect fits of its own (not those of the effects it requires)."""
    return len([k for k, p in lookup(effect).params.items() if p.fit])


def pruned(problem, found: Found) -> Found:
    """The verdict with every effect the final model does not need taken out: each effect
    in turn (a container replaced by what it contains: ``ump_eddy`` by ``ump``) refitted
    without, and left out when the full model does not beat the reduced one by the test
    with the parameters it adds; then each exchanged for a simpler rival where it does not
    beat it (``swapped``). A greedy search adds an effect that helps while another is still
    missing (the rotor-cage lag takes up part of a missing anisotropy); once both are in,
    the lag's tau fits to nothing. The first round's table then flags the effects of the
    verdict as it stands (the claims), each as claimed (``as_claimed``)."""
    verdict, chosen, sse, shift, notes = list(found.verdict), dict(found.chosen), found.sse, found.shift, list(found.notes)
    claims = {}      # each effect kept: its test on top of the rest of the verdict
    for effect in list(reversed(found.verdict)):
        inner = [e for e in contained(effect) if e not in verdict]
        reduced_verdict = [x for e in verdict for x in ([*inner] if e == effect else [e])]
        reduced = {e: p for e, p in chosen.items() if e != effect}
        full = problem.held(chosen, shift)
        test, fit = needed(problem, full, reduced, frozenset(), own_params(effect),
                           found.fitted_models.get(frozenset(reduced)))
        if test.significant:
            claims[effect] = test
            continue
        notes.append(f"{effect} left out of the verdict: with the rest fitted, it does not beat the model without "
                     f"it (statistic {test.statistic:.3g} against {test.threshold:.3g})"
                     + (f"; {', '.join(inner)} in its place" if inner else ""))
        verdict, chosen, sse, shift = reduced_verdict, {**reduced, **fit.params}, fit.sse, fit.shift
    verdict, chosen, sse, shift = swapped(problem, found.first_round, verdict, chosen, sse, shift, notes)
    verdict, chosen, sse, shift, frozen = needed_groups(problem, verdict, chosen, sse, shift, notes)
    nrmse = math.sqrt(max(sse, 0) / problem.measured_power)
    first_round = [as_claimed(r, chosen, nrmse, claims[r.effect]) if r.effect in claims and r.effect in verdict
                   else replace(r, significant=r.effect in verdict) for r in found.first_round]
    return replace(found, verdict=verdict, chosen=chosen, sse=sse, shift=shift, notes=notes, first_round=first_round,
                   frozen=frozen)


def needed(problem, full: Held, reduced: dict, frozen: frozenset, n_params: int, known: Fit | None = None):
    """(the test of ``full`` against the model with the ``reduced`` parameters refitted,
    ``frozen`` held; that refit, or ``known``, the search's own fit of that model). Always
    refitted otherwise: another effect of the verdict, or the effect's own other
    parameters, may take up what the reduction leaves (a balance state a runout's 1X, a
    plain pull's strength and angle a rotor-cage lag)."""
    fit = known if known is not None and not frozen else fit_candidate(problem, None, reduced, frozen)
    return against_reduced(problem, full, fit, n_params), fit


def against_reduced(problem, full: Held, reduced: Fit, n_params: int):
    """The test of the ``full`` model against a ``reduced`` fit that lacks ``n_params`` of
    its parameters (the null: the reduced model is right)."""
    return judge(problem.change(Held.of(reduced), full), n_params, problem.noise.n_samples)


def group_terms(effect: str, group: tuple[str, ...]) -> frozenset:
    """(effect, parameter) pairs of one of an effect's parameter groups."""
    return frozenset((effect, key) for key in group)


def at_defaults(chosen: dict, terms: frozenset) -> dict:
    """The chosen parameters with ``terms`` set to their defaults."""
    out = {e: dict(p) for e, p in chosen.items()}
    for effect, key in terms:
        out.setdefault(effect, {})[key] = lookup(effect).params[key].default
    return out


def needed_groups(problem, verdict, chosen, sse, shift, notes):
    """Each effect of the verdict keeps only the parameter groups the records need (its
    ``parameter_groups``: a runout's shaft orders, an anisotropy's bearings): a group is
    left at its defaults where the model without it is not beaten by the test with its
    parameters (a 2X runout's fit also takes up the model's own 1X error in its 1X terms,
    an anisotropy's second bearing a little of an error outside the catalogue). An effect
    left with no group is left out. Then ``one_speed_balance``. (verdict, chosen, sse,
    shift, frozen)."""
    frozen = frozenset()
    full = problem.held(chosen, shift)
    for effect in list(verdict):
        groups = lookup(effect).parameter_groups
        for group in groups:
            terms = group_terms(effect, group)
            test, fit = needed(problem, full, at_defaults(chosen, terms), frozen | terms, len(terms))
            if test.significant:
                continue
            frozen |= terms
            chosen, sse, shift = fit.params, fit.sse, fit.shift
            full = problem.held(chosen, shift)
        if groups and all(group_terms(effect, g) <= frozen for g in groups):
            notes.append(f"{effect} left out of the verdict: none of its parameters is needed once the rest is fitted")
            verdict = [e for e in verdict if e != effect]
            chosen = {e: p for e, p in chosen.items() if e != effect}
    return one_speed_balance(problem, verdict, chosen, sse, shift, notes, frozen)


def one_speed_balance(problem, verdict, chosen, sse, shift, notes, frozen):
    """At one speed a 1X runout kept is a change of the 1X response, which the verdict names
    a balance state when that explains the records as well (the least-known number of any
    machine; a note says 1X runout would do too), the runout kept at its other orders."""
    one_x = group_terms(PROBE_TRACK, lookup(PROBE_TRACK).parameter_groups[0])
    if (PROBE_TRACK not in verdict or BALANCE in verdict or one_x <= frozen
            or not speeds_held(problem)[0].startswith("at one speed")):
        return verdict, chosen, sse, shift, frozen
    fit = fit_candidate(problem, BALANCE, at_defaults(chosen, one_x), frozen | one_x)
    if against_reduced(problem, problem.held(chosen, shift), fit, 1).significant:
        return verdict, chosen, sse, shift, frozen
    notes.append(f"the 1X change is named {BALANCE}, the runout kept at its other orders: at one speed 1X runout "
                 "explains it equally")
    return [BALANCE, *verdict], fit.params, fit.sse, fit.shift, frozen | one_x


CANCEL_LIMIT = 3.0    # effects whose own changes of the lines sum to this many times their joint change cancel


def cancels(problem, best: Candidate, chosen: dict, verdict: list[str]) -> str | None:
    """A note when ``best`` joins the verdict only by cancelling it: each effect's own change
    of the model's lines (the model with all, less the model without it) is large and they
    nearly sum to nothing, in every record. Two 1X effects over a narrow speed range then
    stand in for a slow change of the 1X they cannot tell apart (a beat longer than the
    record, a drift), with opposed values far from any the record shows alone. None when
    they do not cancel, or when the models have no lines (MuJoCo runs)."""
    effects = [*verdict, best.effect]
    params = {**chosen, **best.fit.params}
    ratios = []
    for part, shift in zip(problem.parts, problem.split(best.fit.names, best.fit.shift)):
        evaluator = part.evaluator(best.fit.names)
        evaluator.set_shift(shift)

        def lines(without):
            kept_params = {e: p for e, p in params.items() if e not in without}
            got = evaluator.lines(part.machine_with(kept_params), part.names_with(kept_params))
            return None if got is None else got[1]

        every = lines(())
        if every is None:
            return None
        own = sum(float(np.linalg.norm(every - lines((e,)))) for e in effects)
        joint = float(np.linalg.norm(every - lines(tuple(effects))))
        ratios.append(own / max(joint, 1e-300))
    ratio = min(ratios)
    if ratio < CANCEL_LIMIT:
        return None
    return (f"{best.effect} on top of {', '.join(verdict)} fitted by cancelling: each changes the model's lines "
            f"{ratio:.1f} times as much as they change them together, so the record does not tell them apart here "
            f"(a change of the 1X response along a narrow speed range, or a beat longer than the record); "
            f"{best.effect} was not added to the verdict")


def fit_round(problem: Problem, effects: list[str], chosen: dict, verdict: list[str], shift, say) -> list[Candidate]:
    """Each effect fitted on top of the chosen ones (their model at its alignment ``shift``)
    and judged; best first."""
    out = []
    for effect in effects:
        say(f"fitting {effect}" + (f" on top of {', '.join(verdict)}" if verdict else ""))
        fit = fit_candidate(problem, effect, chosen)
        out.append(assess(problem, fit, chosen, shift))
    out = refit_contained(problem, out, chosen, shift)
    return ranked(nested(out))


def samples_of(problem, fit: Fit) -> int:
    """The samples per channel of the stretch a fit was fitted on."""
    return problem.noise_seen_by(problem.evaluator(fit.names)).n_samples


def refit_contained(problem: Problem, out: list[Candidate], chosen: dict, shift) -> list[Candidate]:
    """An effect of the round that another contains (``ump`` in ``ump_eddy``) and that
    fitted worse than its container is fitted again from the container's values of its
    parameters: the nesting test then compares the container with the contained effect's
    best fit, not with a fit that stalled short of it."""
    by_effect = {c.effect: c for c in out}
    for c in list(out):
        for inner in (e for e in contained(c.effect) if e in by_effect):
            if c.fit.sse >= by_effect[inner].fit.sse or inner not in c.fit.fitted:
                continue
            again = fit_candidate(problem, inner, {**chosen, inner: dict(c.fit.fitted[inner])})
            if again.sse < by_effect[inner].fit.sse:
                by_effect[inner] = assess(problem, again, chosen, shift)
    return [by_effect[c.effect] for c in out]


def assess(problem: Problem, fit: Fit, chosen: dict, shift) -> Candidate:
    """Judge a fit against the model with the chosen effects (at its alignment ``shift``),
    on the stretch of record it was fitted on; its NRMSE there, and the evidence."""
    evaluator = problem.evaluator(fit.names)
    base = problem.held(chosen, shift)
    judgement = judge(problem.change(base, Held.of(fit)), fit.n_params, samples_of(problem, fit))
    return Candidate(effect=fit.effect, fit=fit, nrmse=math.sqrt(max(fit.sse, 0) / evaluator.measured_power),
                     significant=judgement.significant, score=judgement.score,
                     evidence=evidence(problem, chosen, fit, shift), test=judgement)


def adopt(problem: Problem, best: Candidate, chosen: dict) -> tuple[Candidate, dict, tuple, float]:
    """Add the best candidate to the chosen effects and, where fits are fast, refit
    everything chosen jointly from there (the polish): (best as polished, chosen,
    alignment, squared error of the model with them)."""
    chosen = {**chosen, **best.fit.params}
    shift = best.fit.shift
    evaluator = problem.evaluator(best.fit.names)
    sse = best.fit.sse
    if not evaluator.fast or not problem.covers_record(evaluator):
        # fitted by runs (on a stretch, or with the alignment linearised): the model with it,
        # aligned by runs, over the whole record, so nrmse_after and the final signals agree
        whole, machine = problem.whole_record(best.fit.names), problem.machine_with(chosen)
        whole.set_shift(shift)
        whole.align(machine, best.fit.names)
        sse, shift = float(np.sum(whole.sse(machine, best.fit.names))), whole.shift
        best = replace(best, nrmse=math.sqrt(max(sse, 0) / problem.measured_power))
    if not evaluator.fast:
        return best, chosen, shift, sse
    polish = fit_candidate(problem, None, chosen)
    if polish.sse >= best.fit.sse:
        return best, chosen, shift, sse
    fit = replace(best.fit, sse=polish.sse, shift=polish.shift, params={**best.fit.params, **polish.params},
                  fitted={e: polish.params[e] for e in best.fit.fitted})
    best = replace(best, fit=fit, nrmse=math.sqrt(max(polish.sse, 0) / problem.measured_power))
    return best, {**chosen, **polish.params}, polish.shift, polish.sse
