"""Commissioning an AMB from injection records: the measured frequency responses, held
against the model's, and the machine updated from them (``twin identify``)."""
from __future__ import annotations

from twin.analysis.identify.measured import AxisResponses, responses
from twin.analysis.identify.report import AxisComparison, Identification, compare_axis
from twin.analysis.identify.updating import Update, update, updated_machine
from twin.core.slip import slip_hz
from twin.core.units import RPM
from twin.effects import ALWAYS_ON, build_effects
from twin.linear.model import LinearModel
from twin.linear.responses import injection_responses

__all__ = ["AxisResponses", "AxisComparison", "Identification", "Update", "identify", "updated_machine"]


def compared(measured: list[AxisResponses], machine, names) -> list[AxisComparison]:
    """Each axis' measured responses against the model of ``machine`` with the effects ``names``."""
    effects = build_effects(machine, [n for n in names if n not in ALWAYS_ON])
    out = []
    for m in measured:
        model = LinearModel(machine, effects, m.rpm * RPM, slip_hz(machine, m.rpm) if m.rpm > 0 else 0.0)
        out.append(compare_axis(m, injection_responses(model, m.f_hz, m.axis, m.at), model))
    return out


def identify(records, machine, names, fit: bool = False, progress=None) -> Identification:
    """The identification of injection ``records`` (twin.core.result.Result each) against
    ``machine`` with the effects ``names``; with ``fit``, the machine updated from them."""
    measured = [r for record in records for r in responses(record, machine["controller"]["sensor_gain"])]
    notes = []
    if any(m.currents is None for m in measured):
        notes.append("a record without the coil currents (i_b1x ... i_b2y): no plant, and the update sees "
                     "the loop only through the probes")
    result = Identification([str(r.meta.get("source", "")) for r in records], machine.source,
                            [*ALWAYS_ON, *names], compared(measured, machine, names), notes=notes)
    if fit:
        result.update = update(measured, machine, names, progress=progress)
        if result.update.changes:
            new = updated_machine(result.update, machine, names)
            added = [c.effect for c in result.update.changes if c.effect and c.effect not in names]
            result.updated_axes = compared(measured, new, [*names, *added])
    return result
