"""The report of ``twin modes``: the linear model's rotor modes at one speed (frequency,
damping, whirl, shape, each bearing's equivalent stiffness and damping), the derived
magnet and motor constants, and the damped critical speeds."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.linear.model import critical_speeds
from twin.linear.shapes import BearingEquivalent, ModeShape, mode_shapes
from twin.linear.stability import loop_model, require_stable, unstable_mode

CROSS_SHARE = 0.01      # a bearing is cross-coupled when an off-diagonal term passes this share of the diagonal


@dataclass(frozen=True)
class RotorModes:
    rpm: float
    effects: list[str]
    controller_hz: float | None       # a digital controller's rate (the sampled loop's modes), or None
    modes: list[ModeShape]
    k_s_n_m: float                    # the magnets' negative stiffness per axis
    k_i_n_a: float                    # the force per ampere of control current
    k_m_n_m: float                    # the motor's pull, when ump is on
    critical_speeds: list[dict]

    def to_dict(self) -> dict:
        return {"rpm": self.rpm, "effects": list(self.effects), "controller_hz": self.controller_hz,
                "modes": [m.to_dict() for m in self.modes],
                "derived": {"k_s_n_m": self.k_s_n_m, "k_i_n_a": self.k_i_n_a, "k_m_n_m": self.k_m_n_m},
                "critical_speeds": self.critical_speeds}

    def format(self) -> str:
        lines = [f"rotor modes at {self.rpm:g} rpm ({', '.join(self.effects)}):"]
        if self.controller_hz:
            lines.append(f"  digital controller at {self.controller_hz:g} Hz: the sampled loop's modes")
        lines.append("  frequency      rpm  damping  whirl     shape        plane 2/1   bearing 1: k kN/m  c N s/m"
                     "   bearing 2: k kN/m  c N s/m")
        lines += [mode_line(m) for m in self.modes]
        lines.append("  (plane 2/1: the mode's amplitude at the sensor planes; equivalent bearing: the force at the "
                     "actuator over its displacement for the mode's shape at its frequency, the probes' offset "
                     "included)")
        coupled = [cross_coupling(m.freq_hz, j, b) for m in self.modes
                   for j, b in enumerate(m.bearings, start=1) if is_coupled(b)]
        if coupled:
            lines.append("  cross-coupled bearings (probes and coils apart, or per-axis gains): the k and c above are "
                         "what the mode's whirl feels; the 2x2 matrices, machine frame:")
            lines += coupled
        lines.append(f"derived: k_s = {self.k_s_n_m:.0f} N/m (the magnets' negative stiffness per axis), "
                     f"k_i = {self.k_i_n_a:.2f} N/A, k_m = {self.k_m_n_m:.0f} N/m (the motor's pull, when ump is on)")
        lines.append("damped critical speeds (rpm): "
                     + ", ".join(f"{c['rpm']:.0f} ({c['whirl']})" for c in self.critical_speeds))
        return "\n".join(lines)


def mode_line(m: ModeShape) -> str:
    b1, b2 = m.bearings
    return (f"  {m.freq_hz:7.2f} Hz {m.freq_hz * 60:8.1f}  {m.zeta:7.3f}  {m.whirl:<8}  {m.shape:<11}  "
            f"{m.plane_ratio:+9.3f}   {b1.stiffness_n_m / 1e3:17.1f}  {b1.damping_n_s_m:7.1f}"
            f"   {b2.stiffness_n_m / 1e3:17.1f}  {b2.damping_n_s_m:7.1f}")


def is_coupled(bearing: BearingEquivalent) -> bool:
    """Whether the bearing's 2x2 dynamic stiffness has cross terms (CROSS_SHARE of its diagonal)."""
    K = bearing.matrix
    return K is not None and float(np.max(np.abs([K[0, 1], K[1, 0]]))) > CROSS_SHARE * float(np.max(np.abs(np.diag(K))))


def cross_coupling(freq_hz: float, j: int, bearing: BearingEquivalent) -> str:
    """One line: the bearing's stiffness (kN/m) and damping (N s/m) matrices at the mode."""
    k, c = bearing.stiffness_matrix / 1e3, bearing.damping_matrix

    def pair(a):
        return f"[[{a[0, 0]:.1f}, {a[0, 1]:.1f}], [{a[1, 0]:.1f}, {a[1, 1]:.1f}]]"

    return f"    {freq_hz:7.2f} Hz, bearing {j}: K {pair(k)} kN/m, C {pair(c)} N s/m"


def rotor_modes(machine, names, rpm: float) -> RotorModes:
    """The rotor modes of the machine with the named effects at ``rpm``; UnstableMachine
    (naming the unstable mode) when its closed loop is unstable there."""
    model = loop_model(machine, names, rpm)
    require_stable(model, f"at {rpm:g} rpm: ")
    return RotorModes(rpm=rpm, effects=list(model.effects), controller_hz=machine.controller_hz or None,
                      modes=mode_shapes(model), k_s_n_m=machine.k_s, k_i_n_a=machine.k_i, k_m_n_m=machine.k_m,
                      critical_speeds=critical_speeds(machine, model.effects))


def mode_near(machine, names, rpm: float, freq_hz: float) -> ModeShape | None:
    """The model's rotor mode at ``rpm`` whose half-power band (f +- zeta f) holds
    ``freq_hz``, the nearest such; None when there is none, or the loop is unstable."""
    model = loop_model(machine, names, rpm)
    if unstable_mode(model) is not None:
        return None
    near = [m for m in mode_shapes(model) if abs(freq_hz - m.freq_hz) <= m.zeta * m.freq_hz]
    return min(near, key=lambda m: abs(freq_hz - m.freq_hz), default=None)


def rung_mode_words(mode: ModeShape) -> str:
    """What a line in a residual at ``mode`` is, in words."""
    return (f"the model's {mode.shape} mode ({mode.freq_hz:.2f} Hz, zeta {mode.zeta:.3f}) rung by broadband forces "
            "(process, drive); twin ringing reads it as a mode")
