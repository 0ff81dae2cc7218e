"""The identification: the measured responses held against the model's, axis by axis, and
the update of the machine from them (``twin identify``).

Per injected axis: the measured sensitivity S_bb (a signal at the sensor), its peak (the
lines' largest, refined by a parabola in log frequency through it and its neighbours) and
ISO 14839-3 zone; the model's S at the same lines, its own peak and zone (refined on the
model, twin.linear.stability.axis_margins); the error |S - S_model| against frequency and the
lines where it leaves the measurement's 95% band (BAND_FACTOR standard errors); the plant
y_b/i_b likewise, where the record has the coil currents. The complementary sensitivity
T = 1 - S and, when every axis is injected at its sensor, the 4x4 output sensitivity's
columns (each at its own axis' lines) go to the JSON.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.analysis.identify.measured import BAND_FACTOR, AxisResponses
from twin.linear.responses import ModelResponses
from twin.linear.stability import axis_margins, sensitivities, zone


@dataclass(frozen=True)
class Peak:
    value: float
    freq_hz: float
    zone: str

    def to_dict(self) -> dict:
        return {"value": self.value, "db": 20 * math.log10(self.value), "freq_hz": self.freq_hz, "zone": self.zone}

    def format(self) -> str:
        return f"{self.value:.3f} ({20 * math.log10(self.value):.1f} dB) at {self.freq_hz:.1f} Hz, zone {self.zone}"


def measured_peak(f_hz: np.ndarray, S: np.ndarray) -> Peak:
    """The peak of |S| on the measured lines, refined by a parabola in log f through the
    largest and its two neighbours (the line itself at either end)."""
    mag = np.abs(S)
    i = int(np.argmax(mag))
    f, value = float(f_hz[i]), float(mag[i])
    if 0 < i < len(mag) - 1:
        x = np.log(f_hz[i - 1:i + 2])
        a, b, c = np.polyfit(x, mag[i - 1:i + 2], 2)
        if a < 0:
            top = -b / (2 * a)
            if x[0] <= top <= x[2]:
                f, value = float(math.exp(top)), float(np.polyval([a, b, c], top))
    return Peak(value, f, zone(value))


@dataclass
class Held:
    """One function, measured and model, at the measured lines: the error and its band."""
    name: str
    f_hz: np.ndarray
    measured: np.ndarray
    model: np.ndarray
    se: np.ndarray

    @property
    def error(self) -> np.ndarray:
        return np.abs(self.measured - self.model)

    @property
    def band(self) -> np.ndarray:
        """The 95% band's radius about the measured value."""
        return BAND_FACTOR * self.se

    @property
    def beyond(self) -> np.ndarray:
        """The lines where the model leaves the measurement's band."""
        return self.error > self.band

    @property
    def relative_rms(self) -> float:
        """RMS of the error over RMS of the measured function."""
        return float(np.sqrt(np.mean(self.error ** 2) / np.mean(np.abs(self.measured) ** 2)))

    def to_dict(self) -> dict:
        return {"name": self.name, "f_hz": self.f_hz.tolist(),
                "measured_re": self.measured.real.tolist(), "measured_im": self.measured.imag.tolist(),
                "model_re": self.model.real.tolist(), "model_im": self.model.imag.tolist(),
                "band": self.band.tolist(), "error": self.error.tolist(),
                "lines_beyond_band": int(self.beyond.sum()), "relative_rms_error": self.relative_rms}

    def format(self) -> str:
        out = self.beyond
        where = ""
        if out.any():
            where = f" ({self.f_hz[out].min():.1f}-{self.f_hz[out].max():.1f} Hz)"
        worst = int(np.argmax(self.error / np.maximum(self.band, 1e-300)))
        return (f"{self.name:<6} error {100 * self.relative_rms:.2f}% RMS, largest {self.error[worst]:.3g} at "
                f"{self.f_hz[worst]:.1f} Hz ({self.error[worst] / max(self.band[worst], 1e-300):.2g} x the band); "
                f"{int(out.sum())} of {len(out)} lines beyond the 95% band{where}")


@dataclass
class AxisComparison:
    """The measured responses of one injected axis against the model's."""
    measured: AxisResponses
    model: ModelResponses
    model_peak: Peak | None

    @property
    def sensitivity(self) -> Held | None:
        m = self.measured
        if m.sensitivity is None:
            return None
        return Held("S", m.f_hz, m.sensitivity, self.model.sensitivity, m.sensitivity_se)

    @property
    def plant(self) -> Held | None:
        m = self.measured
        if m.plant is None:
            return None
        return Held("P", m.f_hz, m.plant, self.model.plant, m.plant_se)

    @property
    def measured_peak(self) -> Peak | None:
        S = self.measured.sensitivity
        return None if S is None else measured_peak(self.measured.f_hz, S)

    def held(self) -> list[Held]:
        return [h for h in (self.sensitivity, self.plant) if h is not None]

    def to_dict(self) -> dict:
        m = self.measured
        out = {"source": m.source, "axis": m.axis_name, "at": m.at, "method": m.method, "averages": m.averages,
               "rpm": m.rpm, "lines": len(m.f_hz)}
        if self.measured_peak is not None:
            out["sensitivity_peak"] = self.measured_peak.to_dict()
            out["model_sensitivity_peak"] = self.model_peak.to_dict() if self.model_peak else None
            out["complementary_sensitivity"] = {"re": (1 - m.sensitivity).real.tolist(),
                                                "im": (1 - m.sensitivity).imag.tolist()}
            column = m.probes.copy()
            column[:, m.axis] += 1.0
            out["sensitivity_column"] = {"re": column.real.tolist(), "im": column.imag.tolist()}
        out["functions"] = [h.to_dict() for h in self.held()]
        return out

    def format(self) -> str:
        m = self.measured
        at = "the sensor signal (V)" if m.at == "v" else "the coils' current (A)"
        L = [f"axis {m.axis_name}      signal at {at}, {len(m.f_hz)} lines {m.f_hz[0]:.1f}-{m.f_hz[-1]:.1f} Hz, "
             f"{m.method} over {m.averages} averages, {m.rpm:g} rpm"]
        if self.measured_peak is not None:
            L.append(f"  |S| peak    measured {self.measured_peak.format()}")
            if self.model_peak is not None:
                L.append(f"              model    {self.model_peak.format()}")
        L += [f"  {h.format()}" for h in self.held()]
        return "\n".join(L)


def compare_axis(measured: AxisResponses, model_responses: ModelResponses, model) -> AxisComparison:
    """The comparison of one axis, the model's peak refined on the model itself."""
    peak = None
    if measured.at == "v":
        f = np.geomspace(max(measured.f_hz[0] / 2, 0.1), measured.f_hz[-1], 800)
        S = sensitivities(model, f)[measured.axis]
        margins = axis_margins(model, measured.axis, f, S)
        peak = Peak(margins.sensitivity_peak, margins.peak_hz, margins.zone)
    return AxisComparison(measured, model_responses, peak)


@dataclass
class Identification:
    """``twin identify``'s result: the file's model against the records, the update, and the
    updated model against them."""
    records: list[str]
    machine: str
    effects: list[str]
    axes: list[AxisComparison]
    update: object = None                      # twin.analysis.identify.updating.Update
    updated_axes: list[AxisComparison] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def graded(self) -> dict[str, Peak]:
        """Per injected axis, the peak ISO 14839-3 grades: the updated model's (its curve through
        the measured lines finds the peak between them), or the file's when the update kept it,
        else (no update asked for) the lines'."""
        out = {a.measured.axis_name: a.measured_peak for a in self.axes if a.measured_peak}
        fitted = self.updated_axes or (self.axes if self.update is not None else [])   # the file's model, kept
        out.update({a.measured.axis_name: a.model_peak for a in fitted if a.model_peak})
        return out

    def to_dict(self) -> dict:
        return {"records": self.records, "machine": self.machine, "effects": self.effects,
                "graded": {k: v.to_dict() for k, v in self.graded().items()},
                "axes": [a.to_dict() for a in self.axes],
                "update": self.update.to_dict() if self.update is not None else None,
                "updated_axes": [a.to_dict() for a in self.updated_axes], "notes": self.notes}

    def format(self) -> str:
        L = [f"records       {', '.join(self.records)}", f"model         {self.machine}: {' + '.join(self.effects)}"]
        L += [a.format() for a in self.axes]
        if self.update is not None:
            L.append(self.update.format())
            if self.updated_axes:
                L.append("after the update")
                L += [a.format() for a in self.updated_axes]
                L += [f"graded        {a.measured.axis_name}: |S| peak {a.model_peak.format()} (ISO 14839-3; the "
                      f"updated model through the measured lines, {int((~a.sensitivity.beyond).sum())} of "
                      f"{len(a.measured.f_hz)} within their 95% band)" for a in self.updated_axes if a.model_peak]
        L += [f"note          {n}" for n in self.notes]
        return "\n".join(L)
