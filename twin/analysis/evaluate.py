"""Which evaluator holds a model against a record (twin.analysis.evaluator):

- the harmonic one (twin.analysis.harmonic_evaluator) for a steady record and a model
  whose effects all have a harmonic form: a trial costs milliseconds;
- for a ramp slow against the modes' damping and such a model, the ramp one
  (twin.analysis.ramp_evaluator): quasi-steady windows, each a harmonic steady state;
- the time-domain one (twin.analysis.time_domain_evaluator) otherwise: MuJoCo runs.
"""
from __future__ import annotations

import numpy as np

from twin.analysis.evaluator import Evaluator
from twin.analysis.harmonic_evaluator import HarmonicEvaluator
from twin.analysis.ramp_evaluator import QUASI_STEADY_ETA, RampEvaluator, sweep_rate, window_speed_change
from twin.analysis.time_domain_evaluator import TimeDomainEvaluator
from twin.effects import lookup

__all__ = ["Evaluator", "Evaluators", "HarmonicEvaluator", "TimeDomainEvaluator", "evaluator_for",
           "has_harmonic_form", "is_steady"]


#: Hz, the sampling rate the final check by runs reads a ramp at, at most: a record sampled
#: faster is checked on every n-th sample (the engine's own step, 0.2 ms, then serves; at
#: 20 kHz the step that divides 1 / fs is a quarter of it, four times the run)
CHECK_FS = 5000.0


def check_decimation(fs: float) -> int:
    """Every how many samples the check by runs reads a record sampled at ``fs`` Hz."""
    return max(1, int(fs / CHECK_FS + 1e-6))


def has_harmonic_form(names) -> bool:
    return all(lookup(n).harmonic for n in names)


def is_steady(meas, tol: float = 2e-3) -> bool:
    """Whether the speed stays within ``tol`` (peak to peak, relative) of its mean: by the
    speed column, or, when that varies more (a tachometer's per-revolution speed carries
    the quantisation of its pulse timing), by the rotor angle rebuilt from the keyphasor,
    whose speed is the better measure."""
    sp = meas["speed_rpm"]
    if float(np.ptp(sp)) <= tol * float(np.mean(sp)):
        return True
    if meas.meta.get("angle_from") != "keyphasor":
        return False
    w = np.gradient(meas["theta"], meas.t)
    return float(np.ptp(w)) <= tol * float(np.mean(w))


def evaluator_for(meas, names=(), engine: str = "auto") -> Evaluator:
    """The fastest evaluator that is right for this record and these effects."""
    if engine == "mujoco":
        return TimeDomainEvaluator(meas)
    if engine == "harmonic":
        if not is_steady(meas):
            raise ValueError("the harmonic model needs a steady-speed record; use the MuJoCo engine for ramps")
        return HarmonicEvaluator(meas)
    if is_steady(meas) and has_harmonic_form(names):
        return HarmonicEvaluator(meas)
    return TimeDomainEvaluator(meas)


class Evaluators:
    """The evaluators of one record, each made once and reused.

    For a model with a harmonic form on a steady record, the harmonic evaluator; else a
    time-domain one, which on a steady record (with ``window``, s) holds the model
    against the record's first stretch only: a steady record repeats itself, and each
    trial is a run. The stretch's alignment is the whole record's (the same bounds and
    shifts), so a shift fitted on it holds for ``whole_record``'s evaluator too; an error
    reported beside the record's noise floor comes from ``whole_record``."""

    def __init__(self, meas, window: float | None = None, machine=None, field_free: bool = False):
        """``machine``: the machine a ramp is judged quasi-steady for (without it, a ramp
        goes to MuJoCo runs); ``field_free``: the pull's field angle at the record's start
        is the record's own (twin.analysis.harmonic_evaluator)."""
        self.meas = meas
        self.steady = is_steady(meas)
        self.window = window if self.steady else None
        self._harmonic = HarmonicEvaluator(meas, field_free=field_free) if self.steady else None
        #: a ramp's sweep rate through the modes (twin.analysis.ramp_evaluator), None for a steady record
        self.sweep_rate = None if self.steady or machine is None else sweep_rate(meas, machine)
        self._ramp = (RampEvaluator(meas, max_change=window_speed_change(meas, machine))
                      if self.sweep_rate is not None and self.sweep_rate <= QUASI_STEADY_ETA else None)
        self._time_domain = None if self.steady or self._ramp is not None else TimeDomainEvaluator(meas)
        self._whole_record_time_domain = None
        self._check = None      # the final model's check by runs (check_by_runs)

    @property
    def engine(self) -> str:
        """The engine of the record's main evaluator (harmonic for a steady record)."""
        return self.main.kind

    @property
    def main(self) -> Evaluator:
        """The evaluator of models with a harmonic form."""
        return next(e for e in (self._harmonic, self._ramp, self._time_domain) if e is not None)

    @property
    def measured_power(self) -> float:
        """The record's power, as its main evaluator sums it."""
        return self.main.measured_power

    def for_names(self, names) -> Evaluator:
        """The evaluator a fit of a model with these effects uses."""
        if self._harmonic is not None and has_harmonic_form(names):
            return self._harmonic
        if self._ramp is not None and has_harmonic_form(names):
            return self._ramp
        if self._time_domain is None:
            self._time_domain = TimeDomainEvaluator(self.meas, window=self.window)
        return self._time_domain

    def check_by_runs(self) -> Evaluator | None:
        """A time-domain evaluator of the whole record when models with a harmonic form are
        held against it only approximately (a ramp on quasi-steady windows): MuJoCo runs
        remain the check of the final model, on at most CHECK_FS of its samples a second
        (``check_decimation``). None otherwise."""
        if self._ramp is None:
            return None
        if self._check is None:
            self._check = TimeDomainEvaluator(self.meas, every=check_decimation(self.meas.fs))
        return self._check

    def covers_record(self, evaluator: Evaluator) -> bool:
        """Whether ``evaluator`` holds its model against the whole record (not a stretch)."""
        return evaluator.meas is self.meas

    def whole_record(self, names) -> Evaluator:
        """An evaluator of the whole record for these effects: the fits' own, or else a
        time-domain one of all of it."""
        evaluator = self.for_names(names)
        if self.covers_record(evaluator):
            return evaluator
        if self._whole_record_time_domain is None:
            self._whole_record_time_domain = TimeDomainEvaluator(self.meas)
        return self._whole_record_time_domain
