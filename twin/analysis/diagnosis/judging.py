"""Judging a fitted candidate: is it significant, and how does it rank.

A candidate is *significant* when
  - its drop of the squared error beats the chi-square quantile of its parameter
    count at p = P_FALSE in units of the noise variance (it is not fitting noise), and
  - the drop is at least MATERIAL times the noise power of the record (it matters).
Candidates rank by BIC (squared error over noise variance + p ln N), per sample.

Nesting: an effect that contains another (``ump_eddy`` at tau = 0 is ``ump``; an effect
contains the effects it requires) counts only if it beats the one it contains by the
same test, with the parameters it adds; a tie goes to the simpler effect.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from twin.analysis.diagnosis.problem import NoiseStatistics
from twin.analysis.quantiles import chi2_isf

P_FALSE = 1e-6
MATERIAL = 0.25


@dataclass(frozen=True)
class Judgement:
    significant: bool
    score: float        # BIC change per sample: lower is better


def judge(noise: NoiseStatistics, base_sse: float, sse: float, n_params: int) -> Judgement:
    """Significance and rank of a fit of ``n_params`` parameters that takes the squared
    error from ``base_sse`` to ``sse``, against the noise of the stretch it was fitted on."""
    drop = base_sse - sse
    stat = drop / noise.noise_var
    n = 4 * noise.n_samples
    return Judgement(significant=bool(stat > chi2_isf(P_FALSE, n_params) and drop > MATERIAL * noise.noise_sse),
                     score=(-stat + n_params * math.log(n)) / n)


def ranked(candidates: list) -> list:
    """Candidates (anything with a ``score``) best first."""
    return sorted(candidates, key=lambda c: c.score)


def contained(effect: str) -> list[str]:
    """The effects ``effect`` contains: those it requires, and theirs, apart from the
    always-on ones (at the default of its own parameters it is the model with them)."""
    from twin.effects import ALWAYS_ON, lookup

    out = []
    for r in lookup(effect).requires:
        if r not in ALWAYS_ON:
            out += [*contained(r), r]
    return list(dict.fromkeys(out))


def nested(candidates: list, noise_of) -> list:
    """The candidates of one round (anything with ``effect``, ``significant`` and a ``fit``
    with ``sse`` and ``n_params``), each one that contains another of the round flagged
    significant only if it also beats that one by the test above; ``noise_of(c)`` is the
    noise of the stretch candidate c was fitted on."""
    by_effect = {c.effect: c for c in candidates}
    out = []
    for c in candidates:
        for inner in (by_effect[e] for e in contained(c.effect) if e in by_effect):
            added = max(c.fit.n_params - inner.fit.n_params, 1)
            if c.significant and not judge(noise_of(c), inner.fit.sse, c.fit.sse, added).significant:
                c = replace(c, significant=False)
        out.append(c)
    return out
