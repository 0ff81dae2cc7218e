"""Commissioning an AMB from injection records: the measured frequency responses, held
against the model's, and the machine updated from them (``twin identify``)."""
from __future__ import annotations

from twin.analysis.identify.matrix import SensitivityMatrix, sensitivity_matrix_held
from twin.analysis.identify.measured import AxisResponses, responses
from twin.analysis.identify.report import AxisComparison, Identification, compare_axis
from twin.analysis.identify.updating import Update, update, updated_machine
from twin.core.slip import slip_hz
from twin.core.units import RPM
from twin.effects import ALWAYS_ON, build_effects
from twin.linear.model import LinearModel
from twin.linear.responses import injection_responses

__all__ = ["AxisResponses", "AxisComparison", "Identification", "SensitivityMatrix", "Update", "identify",
           "updated_machine"]


def model_at(machine, names, rpm: float) -> LinearModel:
    """The linear model of ``machine`` with the effects ``names`` at ``rpm``."""
    effects = build_effects(machine, [n for n in names if n not in ALWAYS_ON])
    return LinearModel(machine, effects, rpm * RPM, slip_hz(machine, rpm) if rpm > 0 else 0.0)


def compared(measured: list[AxisResponses], machine, names) -> list[AxisComparison]:
    """Each axis' measured responses against the model of ``machine`` with the effects ``names``."""
    out = []
    for m in measured:
        model = model_at(machine, names, m.rpm)
        out.append(compare_axis(m, injection_responses(model, m.f_hz, m.axis, m.at), model))
    return out


def matrix_held(measured: list[AxisResponses], machine, names) -> SensitivityMatrix | None:
    """The 4x4 sensitivity when the records give every column on one grid at one speed."""
    if len({m.rpm for m in measured}) != 1:
        return None
    return sensitivity_matrix_held(measured, model_at(machine, names, measured[0].rpm))


def identify(records, machine, names, fit: bool = False, progress=None, period_s: float | None = None) -> Identification:
    """The identification of injection ``records`` (twin.core.result.Result each) against
    ``machine`` with the effects ``names``; with ``fit``, the machine updated from them.
    ``period_s``: a periodic signal's period where no sidecar gives it (``responses``)."""
    measured = [r for record in records for r in responses(record, machine["controller"]["sensor_gain"], period_s)]
    notes = []
    if any(m.currents is None for m in measured):
        notes.append("a record without four usable coil currents (i_b1x ... i_b2y: absent, or with gaps): no "
                     "plant, and the update sees the loop only through the probes")
    result = Identification([str(r.meta.get("source", "")) for r in records], machine.source,
                            [*ALWAYS_ON, *names], compared(measured, machine, names), notes=notes,
                            matrix=matrix_held(measured, machine, names))
    if fit:
        result.update = update(measured, machine, names, progress=progress)
        if result.update.changes:
            new = updated_machine(result.update, machine, names)
            added = [c.effect for c in result.update.changes if c.effect and c.effect not in names]
            result.updated_axes = compared(measured, new, [*names, *added])
            result.updated_matrix = matrix_held(measured, new, [*names, *added])
    return result
