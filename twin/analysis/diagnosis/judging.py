"""Judging a fitted candidate: is it significant, and how does it rank.

A candidate is *significant* when
  - its drop of the squared error beats the chi-square quantile of its parameter
    count at p = P_FALSE in units of the noise variance (it is not fitting noise), and
  - the drop is at least MATERIAL times the noise power of the record (it matters).
Candidates rank by BIC (squared error over noise variance + p ln N), per sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.stats import chi2

from twin.analysis.diagnosis.problem import NoiseStatistics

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
    return Judgement(significant=bool(stat > chi2.isf(P_FALSE, n_params) and drop > MATERIAL * noise.noise_sse),
                     score=(-stat + n_params * math.log(n)) / n)


def ranked(candidates: list) -> list:
    """Candidates (anything with a ``score``) best first."""
    return sorted(candidates, key=lambda c: c.score)
