"""Modes from running records (``twin ringing``): the resonances that a running record's
broadband forces (process, drive) ring, read as modes from the probes alone (frequency,
damping, shape, whirl), held against the linear model's at the record's speed, with
which machine values would move them (spectra.py, fitting.py, against_model.py)."""
from __future__ import annotations

import numpy as np

from twin.analysis.identify.updating import MACHINE_VALUES
from twin.analysis.records import frequencies
from twin.analysis.running_modes.against_model import change_onto, model_mode, model_modes, sensitivity
from twin.analysis.running_modes.fitting import ModeFit, read_modes
from twin.analysis.running_modes.report import RunningMode, RunningModes, Sensitivity, SingleValue
from twin.analysis.running_modes.spectra import MIN_SEGMENTS, record_spectra, segment_length
from twin.core.errors import MeasurementError, RecordTooShort
from twin.core.result import INJECTIONS
from twin.core.settings import RINGING_BAND_HZ

__all__ = ["running_modes", "RunningModes", "RunningMode", "ModeFit", "Sensitivity", "SingleValue"]

BAND_HZ = RINGING_BAND_HZ
#: the coarsest resolution a fit takes, Hz: a fifth of the half-power width of a mode with zeta 0.05 at 40 Hz
COARSEST_HZ = 2.5


def running_modes(meas, machine, names, band_hz: tuple[float, float] = BAND_HZ) -> RunningModes:
    """The modes that ring in the record ``meas`` (steady speed), against the model of
    ``machine`` with the effects ``names`` at its speed."""
    require_resolution(meas)
    signals = [c for c in INJECTIONS if c in meas]
    if signals:
        raise MeasurementError(f"{meas.meta.get('source', 'record')}: it holds a test signal ({', '.join(signals)}), "
                               "whose lines are not modes rung by broadband forces: twin identify reads it")
    if meas.mask is not None:
        raise MeasurementError(f"{meas.meta.get('source', 'record')}: the modes are read from a record without gaps")
    spectra = record_spectra(meas, band_hz[1])
    fits = read_modes(spectra, band_hz)
    claimed = [f for f in fits if f.claimed]
    rpm = 60 * frequencies(meas)[0]
    modes = [against_model(machine, names, rpm, f) for f in claimed]
    return RunningModes(measurement=meas.meta.get("source"), rpm=rpm, effects=model_effects(machine, names, rpm),
                        band_hz=tuple(band_hz), duration_s=meas.duration, segments=spectra.segments,
                        resolution_hz=spectra.df, modes=modes, unclaimed=[f for f in fits if not f.claimed],
                        single_values=single_values(machine, names, rpm, modes))


def require_resolution(meas) -> None:
    """RecordTooShort when the record cannot give COARSEST_HZ with its segments."""
    df = meas.fs / segment_length(len(meas), meas.fs)
    if df > COARSEST_HZ:
        segment = 2 ** int(np.ceil(np.log2(meas.fs / COARSEST_HZ)))          # samples for COARSEST_HZ
        need = (MIN_SEGMENTS + 1) * segment / (2 * meas.fs)                      # MIN_SEGMENTS half-overlapping
        raise RecordTooShort(f"{meas.meta.get('source', 'record')}: {meas.duration:.3g} s resolves its modes to "
                             f"{df:.2g} Hz only; reading them needs {COARSEST_HZ:g} Hz (a record of at least "
                             f"{need:.2g} s)")


def model_effects(machine, names, rpm: float) -> list[str]:
    from twin.linear.stability import loop_model

    return list(loop_model(machine, names, rpm).effects)


def against_model(machine, names, rpm: float, fit: ModeFit) -> RunningMode:
    """The fit held against the model's mode, with each machine value's sensitivity."""
    found = model_mode(model_modes(machine, names, rpm), fit)
    if found is None:
        return RunningMode(fit, np.nan, np.nan, "", [])
    f0, z0, whirl = found
    rows = []
    for value, what in MACHINE_VALUES.items():
        df, dz = sensitivity(machine, names, rpm, fit, value, f0)
        change, stderr, _ = change_onto(machine, names, rpm, [fit], value, [f0], [df])
        rows.append(Sensitivity(value, what, df, dz, change, stderr))
    rows.sort(key=lambda s: -abs(s.freq_hz_per_pct))
    return RunningMode(fit, f0, z0, whirl, rows)


def single_values(machine, names, rpm: float, modes: list[RunningMode]) -> list[SingleValue]:
    """Each machine value's one change for every measured mode at once, the best-fitting first."""
    held = [m for m in modes if m.sensitivities]
    if not held:
        return []
    out = []
    for value in MACHINE_VALUES:
        slopes = [next(s.freq_hz_per_pct for s in m.sensitivities if s.value == value) for m in held]
        change, stderr, chi2 = change_onto(machine, names, rpm, [m.fit for m in held], value,
                                           [m.model_freq_hz for m in held], slopes)
        out.append(SingleValue(value, change, stderr, chi2, len(held) - 1))
    return sorted(out, key=lambda s: (s.chi2 if np.isfinite(s.chi2) else np.inf))
