"""The model's answer to a test signal injected into one axis of the loop: the frequency
responses a commissioning measurement reads (ISO 14839-3).

A signal v (V) added to axis b's sensor signal at the controller's input enters the loop
as a reading of v/K_t after the probe electronics (``LinearModel.controller_inputs``); a
current (A) added to axis b's coils enters as a force k_i i along its coil pair
(``current_inputs``). The loop's steady answer at nu is X = loop_matrix(nu)^-1 b, from
which come, per unit of the signal:

- the probes' signals y_r = K_t (what the probe electronics put out, ``controller_view`` X), V;
- the coils' currents i_r (``coil_currents``, the signal itself added at the coils), A;
- the controller's inputs e_r = y_r + v delta_rb, V: column b of the output sensitivity
  S = e / v (``twin.linear.stability.sensitivity_matrix``), and T = 1 - S on its diagonal.

The plant as the loop sees it is y_b / i_b (V/A) of either signal: axis b's probe over its coil
current with the other loops closed (with the planes coupled, not the open-loop G_bb).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INJECTION_POINTS = ("v", "a")


@dataclass(frozen=True)
class ModelResponses:
    """Per unit of a signal at axis ``axis`` (0-3) injected at ``at``: the probes' signals
    (n, 4) V, the coils' currents (n, 4) A and the controller's inputs (n, 4) V at ``f_hz``."""
    f_hz: np.ndarray
    axis: int
    at: str
    probes_v: np.ndarray
    currents_a: np.ndarray
    controller_v: np.ndarray

    @property
    def sensitivity(self) -> np.ndarray:
        """S_bb = e_b / v_b (a signal at the sensor only; NaN for one at the coils)."""
        if self.at != "v":
            return np.full(len(self.f_hz), np.nan + 0j)
        return self.controller_v[:, self.axis]

    @property
    def plant(self) -> np.ndarray:
        """The plant as the loop sees it, y_b / i_b V/A (the other loops closed)."""
        return self.probes_v[:, self.axis] / self.currents_a[:, self.axis]


def injection_responses(model, f_hz, axis: int, at: str = "v") -> ModelResponses:
    """The model's responses (``ModelResponses``) to a unit signal at axis ``axis`` (0-3 for
    b1x, b1y, b2x, b2y) injected at ``at`` ("v": the sensor signal, per V; "a": the coils'
    current, per A), at the frequencies f_hz."""
    if at not in INJECTION_POINTS:
        raise ValueError(f"an injection point is one of {INJECTION_POINTS}, not {at!r}")
    f_hz = np.atleast_1d(np.asarray(f_hz, float))
    nu = 2 * np.pi * f_hz
    K_t = model.suspension.K_t
    unit = np.zeros((len(nu), 4))
    unit[:, axis] = 1.0
    if at == "v":
        inputs = model.controller_inputs(nu, unit / K_t)
    else:
        inputs = model.current_inputs(unit)
    X = np.linalg.solve(model.loop_matrix(nu), inputs[..., None])[..., 0]
    probes = K_t * np.einsum("nrs,ns->nr", model.controller_view(nu), X)
    if at == "v":
        currents = model.coil_currents(nu, X, readings=unit / K_t)
        controller = probes + unit
    else:
        currents = model.coil_currents(nu, X) + unit
        controller = probes
    return ModelResponses(f_hz, axis, at, probes, currents, controller)
