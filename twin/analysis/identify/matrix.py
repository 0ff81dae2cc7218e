"""The measured 4x4 output sensitivity, when every axis is injected at its sensor signal.

Column b of S is what the controller's four inputs see per volt added to sensor b:
e_r / v_b = delta_rb + y_r / v_b (twin.linear.stability.sensitivity_matrix). A record of
axis b gives its column at its own lines; four records on one grid (each axis in turn, the
same --inject-band and --inject-points) give the matrix at each line. Axes injected at
once take disjoint grids, so their columns never share a line: the matrix is then left to
its columns (in each axis' JSON).

The largest singular value sigma_max(S) bounds what any combination of sensor signals
gains through the loop; with the planes coupled by the rotor it lies above each axis'
|S_bb|, which ISO 14839-3 grades. Its peak is refined like an axis' (a parabola in log f
through the largest line and its neighbours); the model's on a dense grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.analysis.identify.measured import AxisResponses
from twin.linear.stability import sensitivity_matrix

AXES = 4
DENSE_LINES = 800        # the model's grid for its own peak


@dataclass(frozen=True)
class MatrixPeak:
    value: float
    freq_hz: float

    def to_dict(self) -> dict:
        return {"value": self.value, "db": 20 * np.log10(self.value), "freq_hz": self.freq_hz}

    def format(self) -> str:
        return f"{self.value:.3f} ({20 * np.log10(self.value):.1f} dB) at {self.freq_hz:.1f} Hz"


@dataclass(frozen=True)
class SensitivityMatrix:
    """S measured at the common lines f_hz (n, 4, 4) and the model's at the same lines."""
    f_hz: np.ndarray
    measured: np.ndarray
    model: np.ndarray
    measured_peak: MatrixPeak
    model_peak: MatrixPeak

    @property
    def relative_error(self) -> np.ndarray:
        """||S - S_model||_2 / ||S_model||_2 at each line."""
        return largest_singular_values(self.measured - self.model) / largest_singular_values(self.model)

    def to_dict(self) -> dict:
        return {"f_hz": self.f_hz.tolist(), "measured_re": self.measured.real.tolist(),
                "measured_im": self.measured.imag.tolist(), "model_re": self.model.real.tolist(),
                "model_im": self.model.imag.tolist(), "sigma_max": largest_singular_values(self.measured).tolist(),
                "sigma_max_model": largest_singular_values(self.model).tolist(),
                "peak": self.measured_peak.to_dict(), "model_peak": self.model_peak.to_dict(),
                "largest_relative_error": float(self.relative_error.max())}

    def format(self) -> str:
        worst = int(np.argmax(self.relative_error))
        return (f"S matrix      all four axes at the sensor, {len(self.f_hz)} common lines: sigma_max(S) peak "
                f"{self.measured_peak.format()} (the lines), model {self.model_peak.format()}; the largest error "
                f"{100 * self.relative_error[worst]:.2g}% of ||S|| at {self.f_hz[worst]:.1f} Hz")


def largest_singular_values(S: np.ndarray) -> np.ndarray:
    """sigma_max of each (4, 4) matrix of S (n, 4, 4)."""
    return np.linalg.svd(S, compute_uv=False)[:, 0]


def measured_columns(measured: list[AxisResponses]) -> dict[int, AxisResponses] | None:
    """The four axes' responses at the sensor on one common grid, by axis, or None."""
    at_sensor = {m.axis: m for m in measured if m.at == "v"}
    if len(at_sensor) < AXES:
        return None
    grid = at_sensor[0].f_hz
    if any(len(m.f_hz) != len(grid) or not np.allclose(m.f_hz, grid, rtol=1e-9) for m in at_sensor.values()):
        return None
    return at_sensor


def columns_matrix(columns: dict[int, AxisResponses]) -> np.ndarray:
    """S (n, 4, 4) from each axis' probe responses: column b = delta_b + y / v_b."""
    n = len(columns[0].f_hz)
    S = np.empty((n, AXES, AXES), complex)
    for b, m in columns.items():
        S[:, :, b] = m.probes
        S[:, b, b] += 1.0
    return S


def peak_on_lines(f_hz: np.ndarray, values: np.ndarray) -> MatrixPeak:
    """The largest value, refined by a parabola in log f through it and its neighbours."""
    i = int(np.argmax(values))
    f, top = float(f_hz[i]), float(values[i])
    if 0 < i < len(values) - 1:
        x = np.log(f_hz[i - 1:i + 2])
        a, b, c = np.polyfit(x, values[i - 1:i + 2], 2)
        if a < 0 and x[0] <= -b / (2 * a) <= x[2]:
            f, top = float(np.exp(-b / (2 * a))), float(np.polyval([a, b, c], -b / (2 * a)))
    return MatrixPeak(top, f)


def sensitivity_matrix_held(measured: list[AxisResponses], model) -> SensitivityMatrix | None:
    """The measured matrix against ``model``'s (twin.linear.model.LinearModel at the records'
    speed), or None when the records do not give all four columns on one grid."""
    columns = measured_columns(measured)
    if columns is None:
        return None
    f_hz = columns[0].f_hz
    S = columns_matrix(columns)
    dense = np.geomspace(max(f_hz[0] / 2, 0.1), f_hz[-1], DENSE_LINES)
    return SensitivityMatrix(f_hz, S, sensitivity_matrix(model, f_hz), peak_on_lines(f_hz, largest_singular_values(S)),
                             peak_on_lines(dense, largest_singular_values(sensitivity_matrix(model, dense))))
