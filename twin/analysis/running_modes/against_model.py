"""The modes read from a running record held against the linear model's at the record's
speed, and what in the machine file would move the model's onto them.

- **The model's mode.** Of the model's rotor modes (twin.linear.shapes.mode_shapes) the
  ones of the measured shape (cylindrical or conical) and whirl; a measured pair (forward
  and backward rung alike, as broadband forces on an isotropic rotor ring them) is held
  against the mean of the model's forward and backward modes of that shape; the nearest
  in frequency of those.
- **Sensitivities.** Each machine value of twin.analysis.identify's MACHINE_VALUES moved
  by +-1% (``machine_with``), the model's mode followed: d f / d p and d zeta / d p per 1%,
  central differences.
- **The single-value change.** For each value the change that puts the model's frequency
  on the measured one: Newton's steps on the model (from the sensitivity), with its
  standard error sigma_f / |d f / d p|; and one change of that value for all the measured
  modes at once (weighted least squares on their frequencies) with its chi-square, which
  says whether that one value explains them all.
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.identify.updating import MACHINE_VALUES, machine_with
from twin.analysis.running_modes.fitting import ModeFit
from twin.linear.shapes import mode_shapes
from twin.linear.stability import loop_model

STEP = 0.01            # the sensitivities' step: 1% of each value
NEWTON_STEPS = 4
LARGEST_CHANGE = 0.5   # a single-value change beyond +-50% is not followed


def model_modes(machine, names, rpm: float):
    """The model's rotor modes (ModeShape) at ``rpm``."""
    return mode_shapes(loop_model(machine, names, rpm))


def model_mode(modes, fit: ModeFit, near_hz: float | None = None) -> tuple[float, float, str] | None:
    """(f Hz, zeta, whirl) of the model's mode to hold ``fit`` against (module doc), nearest
    ``near_hz`` (default the fit's frequency); None when the model has none of that shape."""
    same = [m for m in modes if m.shape == fit.shape]
    if not same:
        return None
    near = fit.freq_hz if near_hz is None else near_hz
    if fit.whirl == "forward and backward":
        pairs = paired(same)
        f, z = min(pairs, key=lambda p: abs(p[0] - near))
        return f, z, "forward and backward"
    chosen = [m for m in same if m.whirl in (fit.whirl, "planar")] or same
    m = min(chosen, key=lambda m: abs(m.freq_hz - near))
    return m.freq_hz, m.zeta, m.whirl


def paired(modes) -> list[tuple[float, float]]:
    """(mean f, mean zeta) of each forward mode with its nearest backward one of the same
    shape; a mode without a partner alone."""
    fw = [m for m in modes if m.whirl == "forward"]
    bw = [m for m in modes if m.whirl == "backward"]
    rest = [(m.freq_hz, m.zeta) for m in modes if m.whirl not in ("forward", "backward")]
    if not fw or not bw:
        return rest + [(m.freq_hz, m.zeta) for m in fw + bw]
    out = []
    for m in fw:
        b = min(bw, key=lambda b: abs(b.freq_hz - m.freq_hz))
        out.append((0.5 * (m.freq_hz + b.freq_hz), 0.5 * (m.zeta + b.zeta)))
    return out + rest


def followed(machine, names, rpm: float, fit: ModeFit, near_hz: float) -> tuple[float, float]:
    """(f Hz, zeta) of the model's mode for ``fit`` on ``machine``, nearest ``near_hz``."""
    found = model_mode(model_modes(machine, names, rpm), fit, near_hz)
    return (math.nan, math.nan) if found is None else found[:2]


def sensitivity(machine, names, rpm: float, fit: ModeFit, value: str, near_hz: float) -> tuple[float, float]:
    """(d f / d p Hz, d zeta / d p) per 1% of the machine value, central differences."""
    up = followed(machine_with(machine, {value: 1 + STEP}), names, rpm, fit, near_hz)
    down = followed(machine_with(machine, {value: 1 - STEP}), names, rpm, fit, near_hz)
    return 0.5 * (up[0] - down[0]), 0.5 * (up[1] - down[1])


def change_onto(machine, names, rpm: float, fits: list[ModeFit], value: str, starts: list[float],
                slopes: list[float]) -> tuple[float, float, float]:
    """(relative change of ``value``, its standard error, chi-square over the modes) that
    puts the model's frequencies of ``fits`` on the measured ones, by Gauss-Newton steps
    from the sensitivities (``starts``: the file's frequencies, ``slopes``: Hz per 1%)."""
    f_meas = np.array([m.freq_hz for m in fits])
    sigma = np.array([max(m.freq_stderr_hz, 1e-9) for m in fits])
    slope = np.array(slopes) / STEP                       # Hz per unit of relative change
    if not np.any(np.abs(slope) > 0):
        return math.nan, math.nan, math.nan
    weight = (slope / sigma) ** 2
    x, f_model = 0.0, np.array(starts)
    for _ in range(NEWTON_STEPS):
        x += float(np.sum(slope * (f_meas - f_model) / sigma ** 2) / np.sum(weight))
        if abs(x) > LARGEST_CHANGE:
            return math.copysign(math.inf, x), math.nan, math.nan
        moved = machine_with(machine, {value: 1 + x})
        f_model = np.array([followed(moved, names, rpm, m, f0)[0] for m, f0 in zip(fits, starts)])
    chi2 = float(np.sum(((f_meas - f_model) / sigma) ** 2))
    return x, float(1 / math.sqrt(np.sum(weight))), chi2
