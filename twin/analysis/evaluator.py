"""The interface of an evaluator: a model held against one record (or a stretch of it).

An evaluator gives a model's probe signals over its record and their squared error per
channel; it carries the nuisance the record leaves open about the rotor angle (the
alignment: a few shifts, each in [-1, 1] in units of its bound); and it gives the normal
equations of parameters that the model is linear in, so that a fit can solve for them
instead of searching. A model is a machine (twin.core.machine) and the names of the
effects it runs.

Two implement it: twin.analysis.harmonic_evaluator (the harmonic steady state, for steady
records) and twin.analysis.time_domain_evaluator (MuJoCo runs); twin.analysis.evaluate
picks one for a record.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Callable, ClassVar

import numpy as np

from twin.core.catalogue import ALWAYS_ON
from twin.core.result import Result

#: effects a model never builds as added effects: the always-on ones (each evaluator's
#: model has them anyway) and the backup bearings' contact
NOT_ADDED = (*ALWAYS_ON, "touchdown")


def added_effects(names) -> list[str]:
    """The effects a model adds to the always-on ones."""
    return [n for n in names if n not in NOT_ADDED]


class Evaluator(ABC):
    """A model held against the record ``meas``.

    Class attributes say what a trial costs, for the fits: ``fast`` (a trial costs
    milliseconds, not a simulation: worth refining further fits on), ``refine_starts``
    (how many of the best starting points a fit refines) and ``max_trials`` (trials per
    refinement)."""

    kind: ClassVar[str]              # the engine's name in the reports
    fast: ClassVar[bool]
    refine_starts: ClassVar[int]
    max_trials: ClassVar[int]

    meas: Result                     # the record, or the stretch of it, the model is held against
    measured_power: float            # sum of the de-meaned record's squares over channels and kept samples, m^2

    # the model and its error -------------------------------------------------------
    @abstractmethod
    def signals(self, machine, names) -> np.ndarray:
        """The model's probe readings (4, N), m, at the record's samples."""

    @abstractmethod
    def sse(self, machine, names) -> np.ndarray:
        """Squared error of each channel (4,), m^2 summed over the kept samples."""

    def nrmse(self, machine, names) -> float:
        return float(math.sqrt(max(float(np.sum(self.sse(machine, names))), 0.0) / self.measured_power))

    def lines(self, machine, names) -> tuple[np.ndarray, np.ndarray] | None:
        """The model as lines: (frequency Hz of each, complex amplitudes (n, 4) per channel),
        or None for a model known only in time."""
        return None

    # the rotor-angle alignment (nuisance) ---------------------------------------------
    @abstractmethod
    def shift_bounds(self) -> tuple[float, ...]:
        """The bound of each alignment shift in its unit; () when the model needs no alignment."""

    @property
    def n_shift(self) -> int:
        """How many alignment shifts a fit adjusts besides the model's parameters."""
        return len(self.shift_bounds())

    @abstractmethod
    def set_shift(self, x) -> None:
        """Align the model: ``x`` holds one value in [-1, 1] per shift (units of ``shift_bounds``)."""

    @abstractmethod
    def align(self, machine, names) -> dict | None:
        """Fit the alignment alone, for this model; the alignment (None: nothing to align)."""

    @abstractmethod
    def alignment(self) -> dict | None:
        """The present alignment in physical units, or None when the model needs none."""

    # linear parameters ---------------------------------------------------------------
    @abstractmethod
    def normal_equations(self, model: Callable[[np.ndarray], object], names, n: int,
                         step: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Normal equations H x = g of the least squares in ``n`` real parameters x that the
        model is linear in: ``model(x)`` is the machine at x, ``model(0)`` the one without
        them; the model's derivatives by differences of ``step``. None when the model at
        x = 0 cannot run."""
