"""The identification: the measured responses held against the model's, axis by axis, and
the update of the machine from them (``twin identify``).

Per injected axis: the measured sensitivity S_bb (a signal at the sensor), its peak (the
lines' largest, refined by a parabola in log frequency through it and its neighbours) and
ISO 14839-3 zone; the model's S at the same lines, its own peak and zone (refined on the
model, twin.linear.stability.axis_margins); the error |S - S_model| against frequency and the
lines where it leaves the measurement's 95% band (AxisResponses.band_factor sigma); the plant
y_b/i_b likewise, where the record has the coil currents. The complementary sensitivity
T = 1 - S and each axis' column of the 4x4 output sensitivity go to the JSON; when every
axis is injected at its sensor on one grid, the matrix itself (twin.analysis.identify.matrix).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.analysis.diagnosis.judging import P_FALSE
from twin.analysis.identify.matrix import DENSE_LINES, SensitivityMatrix, peak_on_lines
from twin.analysis.identify.measured import AxisResponses
from twin.analysis.quantiles import matched_chi2_isf
from twin.core.result import CURRENTS, DISPLACEMENTS
from twin.linear.responses import ModelResponses
from twin.linear.stability import axis_margins, sensitivities, zone


LOW_COHERENCE = 0.9     # a line whose coherence is below this is one the noise shares


@dataclass(frozen=True)
class Peak:
    """A sensitivity peak, its frequency and zone; ``band``: a measured one's 95% radius at
    its line (NaN for a model's)."""
    value: float
    freq_hz: float
    zone: str
    band: float = math.nan

    def to_dict(self) -> dict:
        out = {"value": self.value, "db": 20 * math.log10(self.value), "freq_hz": self.freq_hz, "zone": self.zone}
        return out if math.isnan(self.band) else {**out, "band": self.band}

    def format(self) -> str:
        band = "" if math.isnan(self.band) else f" +- {self.band:.2g}"
        return (f"{self.value:.3f}{band} ({20 * math.log10(self.value):.1f} dB) at {self.freq_hz:.1f} Hz, "
                f"zone {self.zone}")


def measured_peak(f_hz: np.ndarray, S: np.ndarray, band: np.ndarray, coherent: np.ndarray) -> Peak | None:
    """The peak of |S| on the measured lines whose coherence holds (``coherent``), refined by a
    parabola in log f through the largest and its two neighbours among them, with the band
    at that line; None when no line is coherent."""
    if not coherent.any():
        return None
    f_hz, S, band = f_hz[coherent], S[coherent], band[coherent]
    top = peak_on_lines(f_hz, np.abs(S))
    i = int(np.argmax(np.abs(S)))
    return Peak(top.value, top.freq_hz, zone(top.value), float(band[i]))


@dataclass
class Held:
    """One function, measured and model, at the measured lines: the error and its band."""
    name: str
    f_hz: np.ndarray
    measured: np.ndarray
    model: np.ndarray
    sigma: np.ndarray          # the measurement's standard error with the model's floor
    unit: str = ""             # of the function's values ("" for S, V/V; "V/A" for the plant)
    band_factor: float = math.sqrt(math.log(20))   # the 95% band's radius over sigma (AxisResponses.band_factor)
    line_variance: float = 4.0                      # a line's chi2 term's variance for a right model

    @property
    def error(self) -> np.ndarray:
        return np.abs(self.measured - self.model)

    @property
    def band(self) -> np.ndarray:
        """The 95% band's radius about the measured value."""
        return self.band_factor * self.sigma

    @property
    def beyond(self) -> np.ndarray:
        """The lines where the model leaves the measurement's band."""
        return self.error > self.band

    @property
    def chi2(self) -> float:
        """sum 2 |error|^2 / sigma^2: chi-square of 2 degrees a line when the model is right."""
        return float(np.sum(2 * self.error ** 2 / np.maximum(self.sigma, 1e-300) ** 2))

    @property
    def holds(self) -> bool:
        """Whether the model holds the measured lines: chi2 within its quantile at P_FALSE (the
        quantile of a sum of the lines' terms, their mean 2 and variance ``line_variance``)."""
        n = len(self.f_hz)
        return self.chi2 <= matched_chi2_isf(P_FALSE, 2 * n, n * self.line_variance)

    @property
    def relative_rms(self) -> float:
        """RMS of the error over RMS of the measured function."""
        return float(np.sqrt(np.mean(self.error ** 2) / np.mean(np.abs(self.measured) ** 2)))

    def to_dict(self) -> dict:
        return {"name": self.name, "f_hz": self.f_hz.tolist(),
                "measured_re": self.measured.real.tolist(), "measured_im": self.measured.imag.tolist(),
                "model_re": self.model.real.tolist(), "model_im": self.model.imag.tolist(),
                "unit": self.unit or "1", "band": self.band.tolist(), "error": self.error.tolist(),
                "lines_beyond_band": int(self.beyond.sum()), "relative_rms_error": self.relative_rms}

    def format(self) -> str:
        out = self.beyond
        where = ""
        if out.any():
            where = f" ({self.f_hz[out].min():.1f}-{self.f_hz[out].max():.1f} Hz)"
        worst = int(np.argmax(self.error / np.maximum(self.band, 1e-300)))
        unit = f" {self.unit}" if self.unit else ""
        return (f"{self.name:<6} error {100 * self.relative_rms:.2f}% RMS, largest {self.error[worst]:.3g}{unit} at "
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
        return Held("S", m.f_hz, m.sensitivity, self.model.sensitivity, m.sensitivity_sigma, "", m.band_factor,
                    m.line_variance)

    @property
    def plant(self) -> Held | None:
        m = self.measured
        if m.plant is None:
            return None
        return Held("P", m.f_hz, m.plant, self.model.plant, m.plant_sigma, "V/A", m.band_factor, m.line_variance)

    @property
    def measured_peak(self) -> Peak | None:
        """The lines' peak of S, from the lines whose probe coherence is LOW_COHERENCE or more."""
        m = self.measured
        if m.sensitivity is None:
            return None
        coherent = m.coherence[:, m.axis] >= LOW_COHERENCE
        return measured_peak(m.f_hz, m.sensitivity, m.band_factor * m.sensitivity_sigma, coherent)

    def held(self) -> list[Held]:
        return [h for h in (self.sensitivity, self.plant) if h is not None]

    def to_dict(self) -> dict:
        m = self.measured
        out = {"source": m.source, "axis": m.axis_name, "at": m.at, "method": m.method, "averages": m.averages,
               "rpm": m.rpm, "lines": len(m.f_hz), "lines_beside_rotation_left_out": m.near_rotation,
               "unread_steps_hz": list(m.unread_steps_hz)}
        if m.sensitivity is not None:
            out["sensitivity_peak"] = self.measured_peak.to_dict() if self.measured_peak else None
            out["model_sensitivity_peak"] = self.model_peak.to_dict() if self.model_peak else None
            out["complementary_sensitivity"] = {"re": (1 - m.sensitivity).real.tolist(),
                                                "im": (1 - m.sensitivity).imag.tolist()}
            column = m.probes.copy()
            column[:, m.axis] += 1.0
            out["sensitivity_column"] = {"re": column.real.tolist(), "im": column.imag.tolist()}
        out["functions"] = [h.to_dict() for h in self.held()]
        names = [*DISPLACEMENTS, *(CURRENTS if m.currents is not None else ())]
        out["coherence"] = {name: m.coherence[:, k].tolist() for k, name in enumerate(names)}
        return out

    def coherence_text(self) -> str:
        """The injected axis' own probe's (and coil's) coherence over the lines."""
        m = self.measured
        parts = [f"{DISPLACEMENTS[m.axis]} {m.coherence[:, m.axis].min():.4g}"]
        if m.currents is not None:
            parts.append(f"{CURRENTS[m.axis]} {m.coherence[:, 4 + m.axis].min():.4g}")
        low = int((m.coherence[:, m.axis] < LOW_COHERENCE).sum())
        return (f"  coherence   lowest over the lines: {', '.join(parts)}; {low} line(s) of the probe below "
                f"{LOW_COHERENCE:g}")

    def format(self, measured_too: bool = True) -> str:
        """The axis' lines; ``measured_too`` False leaves out what the record alone says (the
        lines' peak, the coherence: an updated model's lines after the file's)."""
        m = self.measured
        at = "the sensor signal (V)" if m.at == "v" else "the coils' current (A)"
        left_out = f" ({m.near_rotation} beside the rotation's lines left out)" if m.near_rotation else ""
        how = {"stepped": f"a stepped sine read in {m.averages} blocks a step",
               "periodic": f"periodic averaging of {m.averages} periods"}.get(m.method,
                                                                           f"Welch's H1 over {m.averages} segments")
        L = [f"axis {m.axis_name}      signal added to {at}, {len(m.f_hz)} lines {m.f_hz[0]:.1f}-{m.f_hz[-1]:.1f} Hz"
             f"{left_out}, {how}, {m.rpm:g} rpm"]
        if m.unread_steps_hz:
            L.append(f"  unread      {len(m.unread_steps_hz)} step(s) at {min(m.unread_steps_hz):.3g}-"
                     f"{max(m.unread_steps_hz):.3g} Hz: too short for {m.averages} blocks of whole cycles after "
                     "the fade (a longer --duration reads them)")
        if m.at == "a":
            L.append("  no zone     a signal at the coils' current gives the plant, not the sensitivity "
                     "(ISO 14839-3 grades a signal at the sensor: AT v)")
        if m.sensitivity is not None:
            if measured_too and self.measured_peak is not None:
                L.append(f"  |S| peak    lines    {self.measured_peak.format()} (the largest coherent line, refined)")
            elif measured_too:
                L.append(f"  |S| peak    lines    none: no line's coherence reaches {LOW_COHERENCE:g} (a larger "
                         "signal, or more averages)")
            if self.model_peak is not None:
                L.append(f"  {'' if measured_too else '|S| peak':<10}  model    {self.model_peak.format()}")
        if measured_too:
            L.append(self.coherence_text())
        L += [f"  {h.format()}" for h in self.held()]
        return "\n".join(L)


def compare_axis(measured: AxisResponses, model_responses: ModelResponses, model) -> AxisComparison:
    """The comparison of one axis, the model's peak refined on the model itself."""
    peak = None
    if measured.at == "v":
        f = np.geomspace(max(measured.f_hz[0] / 2, 0.1), measured.f_hz[-1], DENSE_LINES)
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
    matrix: SensitivityMatrix | None = None            # all four axes at the sensor on one grid
    updated_matrix: SensitivityMatrix | None = None

    def graded(self) -> dict[str, tuple[Peak, str]]:
        """Per injected axis at the sensor, the peak ISO 14839-3 grades and what it is read from:
        the updated model's when it holds the measured lines (its curve finds the peak between
        them), else the file's model's when it holds them, else the lines' own largest."""
        out = {}
        for a in self.axes:
            if a.measured.sensitivity is None:
                continue
            name = a.measured.axis_name
            after = next((b for b in self.updated_axes if b.measured.source == a.measured.source
                          and b.measured.axis_name == name), None)
            if after is not None and after.sensitivity.holds:
                out[name] = (after.model_peak, "the updated model, which holds the measured lines")
            elif a.sensitivity.holds:
                out[name] = (a.model_peak, "the model, which holds the measured lines")
            elif a.measured_peak is not None:
                out[name] = (a.measured_peak, "the measured lines (the model does not hold them; lines can "
                                              "undercut a peak between them: a denser grid about it, --inject-band "
                                              "and --inject-points, or more signal reads it closer)")
        return out

    def to_dict(self) -> dict:
        return {"records": self.records, "machine": self.machine, "effects": self.effects,
                "graded": {k: {**peak.to_dict(), "from": source} for k, (peak, source) in self.graded().items()},
                "axes": [a.to_dict() for a in self.axes],
                "update": self.update.to_dict() if self.update is not None else None,
                "updated_axes": [a.to_dict() for a in self.updated_axes], "notes": self.notes,
                "sensitivity_matrix": self.matrix.to_dict() if self.matrix is not None else None,
                "updated_sensitivity_matrix": self.updated_matrix.to_dict() if self.updated_matrix is not None
                else None}

    def format(self) -> str:
        L = [f"records       {', '.join(self.records)}", f"model         {self.machine}: {' + '.join(self.effects)}"]
        L += [a.format() for a in self.axes]
        L += [self.matrix.format()] if self.matrix is not None else []
        if self.update is not None:
            L.append(self.update.format())
            if self.updated_axes:
                L.append("after the update")
                L += [a.format(measured_too=False) for a in self.updated_axes]
                L += [self.updated_matrix.format()] if self.updated_matrix is not None else []
        L += [f"graded        {axis}: |S| peak {peak.format()} (ISO 14839-3), from {source}"
              for axis, (peak, source) in self.graded().items()]
        L += [f"note          {n}" for n in self.notes]
        return "\n".join(L)
