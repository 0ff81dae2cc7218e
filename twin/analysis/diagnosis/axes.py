"""The machine file's coil axes held against the record's coil currents.

Turning an isotropic machine's probes and coils together is a symmetry of its
displacements: a record alone cannot tell the axes' angle, and read with the wrong
angle its balance state (and the pull's field angle) come out turned by the error, a
confident fit with the balancing advice off by that angle. The weight can tell: its
steady current (twin.analysis.currents.weight_currents) is carried by each bearing's coil
pairs as their axes see the upward force, W_j sin a_j / k_i on the x coils and
W_j cos a_j / k_i on the y coils. A record with its coil currents (i_b1x ... i_b2y) whose
mean currents per bearing disagree with the machine's, beyond their noise and a share of
the weight current for bias and offset errors, says the machine file is wrong; the angle
the currents imply is atan2(mean x, mean y) per bearing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.analysis import signals as analysis
from twin.analysis.currents import weight_currents
from twin.sim.currents import CURRENTS

#: a mean current off the model's by less than this share of the bearing's weight current
#: is taken for bias, offset and calibration error (a 20 um probe offset moves it ~2.4 %
#: on the reference machine)
WEIGHT_CURRENT_TOLERANCE = 0.10
#: and by less than this many standard errors of the measured mean, for its noise
MEAN_SIGMAS = 4.0
#: an implied angle within this of the file's is a disagreement of the current's size, not its angle, deg
ANGLE_TOLERANCE_DEG = 3.0


@dataclass(frozen=True)
class BearingCurrents:
    """One bearing's mean coil currents against the machine's weight currents."""
    bearing: int
    measured_a: tuple[float, float]      # the x and y coil pairs' mean currents, A
    model_a: tuple[float, float]         # the machine's weight currents, A
    tolerance_a: float                   # the disagreement allowed, A

    @property
    def disagrees(self) -> bool:
        return math.hypot(self.measured_a[0] - self.model_a[0], self.measured_a[1] - self.model_a[1]) > self.tolerance_a

    @property
    def implied_angle_deg(self) -> float:
        """The coils' x axis from the machine's, deg, that would carry the weight with these means."""
        return math.degrees(math.atan2(*self.measured_a))

    @property
    def model_angle_deg(self) -> float:
        return math.degrees(math.atan2(*self.model_a))

    @property
    def angle_off(self) -> bool:
        d = (self.implied_angle_deg - self.model_angle_deg + 180.0) % 360.0 - 180.0
        return abs(d) > ANGLE_TOLERANCE_DEG


def bearing_currents(meas, machine) -> list[BearingCurrents] | None:
    """Per bearing, the record's mean coil currents (whole revolutions) against the
    machine's; None when the record has not all four current columns."""
    if not all(c in meas for c in CURRENTS):
        return None
    cur = np.vstack([np.asarray(meas[c], float) for c in CURRENTS])
    kept = np.all(np.isfinite(cur), axis=0)
    if kept.sum() < 16:
        return None
    cur, th = cur[:, kept], np.asarray(meas["theta"], float)[kept]
    rev = analysis.revolutions(th).astype(int)
    whole = rev < rev[-1] if rev[-1] >= 2 else np.ones(len(th), bool)   # the last, partial revolution left out
    cur, rev = cur[:, whole], rev[whole]
    n_rev = int(rev.max() - rev.min() + 1)
    mean = cur.mean(axis=1)
    if n_rev >= 3:      # the revolutions' means: the 1X and its orders average out of each
        per_rev = np.vstack([np.bincount(rev - rev.min(), weights=c) / np.bincount(rev - rev.min()) for c in cur])
        se = per_rev.std(axis=1, ddof=1) / math.sqrt(n_rev)
    else:
        se = cur.std(axis=1) / math.sqrt(cur.shape[1])
    model = weight_currents(machine)
    scale = max(float(np.hypot(model[0::2], model[1::2]).mean()), 1e-12)
    out = []
    for j in range(2):
        w = float(np.hypot(*model[2 * j:2 * j + 2]))
        tol = WEIGHT_CURRENT_TOLERANCE * max(w, 0.5 * scale) + MEAN_SIGMAS * float(np.hypot(*se[2 * j:2 * j + 2]))
        out.append(BearingCurrents(j + 1, (float(mean[2 * j]), float(mean[2 * j + 1])),
                                   (float(model[2 * j]), float(model[2 * j + 1])), tol))
    return out


def axes_doubt(records, machine) -> str | None:
    """A note when a record's coil currents disagree with the machine's weight currents
    (the axis angle each bearing's currents imply, or their size), None when they agree
    or no record has currents."""
    parts, turned = [], False
    for meas in records:
        bearings = bearing_currents(meas, machine)
        if not bearings or not any(b.disagrees for b in bearings):
            continue
        turned |= any(b.disagrees and b.angle_off for b in bearings)
        said = "; ".join(
            f"bearing {b.bearing}: x {b.measured_a[0]:.3f} A, y {b.measured_a[1]:.3f} A where the machine file's "
            f"axes give {b.model_a[0]:.3f}, {b.model_a[1]:.3f} A"
            + (f", the weight carried as by coils at {b.implied_angle_deg:.1f} deg "
               f"(the file says {b.model_angle_deg:.1f})" if b.angle_off else "")
            for b in bearings)
        source = f"{meas.meta.get('source')}: " if len(records) > 1 else ""
        parts.append(source + said)
    if not parts:
        return None
    why = ("The machine file's geometry.actuator_angle_deg (and with it likely sensor_angle_deg) may be wrong: "
           "turning an isotropic machine's axes is a symmetry of the displacements, which then fit with the "
           "balance state and the pull's field angle turned by the error, so the verdict's angles (and the "
           "balancing advice) cannot be trusted until the machine file agrees with the currents" if turned else
           "The weight's current is off in size, not in angle: the machine file's rotor mass, bearing positions "
           "or k_i (bias current, gap, magnet gain) may be wrong, or the currents' calibration; the fitted "
           "values rest on that data")
    return ("the coil currents do not carry the weight as the machine file says (mean currents: "
            + " | ".join(parts) + "). " + why)
