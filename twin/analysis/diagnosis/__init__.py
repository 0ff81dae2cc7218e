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

Modules: ``problem`` (the measurement, base model and noise statistics), ``fitting``
(fit_candidate), ``judging`` (significance and rank), ``evidence`` (the evidence in
words, unexplained lines), ``report`` (Candidate, Diagnosis), ``search`` (diagnose).
"""
from twin.analysis.diagnosis.report import Candidate, Diagnosis, Variant, applied_machine, variant_signals
from twin.analysis.diagnosis.search import diagnose, diagnose_records

__all__ = ["Candidate", "Diagnosis", "Variant", "applied_machine", "diagnose", "diagnose_records", "variant_signals"]
