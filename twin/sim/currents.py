"""The coil currents of a run, from what it recorded: each radial axis' control current
i_c (A), the current the PID adds to the bias of its magnet pair.

The run records the AMB's force at each actuator plane, F = k_s X_b + k_i i_amb
(twin.effects.amb), with X_b the rotor's displacement there. The rotor is rigid, so X_b
follows from the displacements at the two sensor planes; those are the recorded
readings less what the reading laws add to them (probe runout: the probes read it, the
rotor does not move by it), which are evaluated again on the record (its time, angle,
speed and slip, and the readings as the rotor's position). The current is then
    i = g (F - k_s X_b) / k_i,
g the controller gain factors the effects declare (``GainFactors``: an effect that
scales an axis' gain scales its current), plus the rows of the effects that change the
coils' current (``adds_current``: an amplifier's lag, a delay) over k_i. A probe lag
(sensor_lag) is left in the readings the rotor's position is taken from. A digital controller's current is the held
one (the record samples at its ticks). With gravity the y currents carry the weight
(m g z_b2 / (k_i (z_b2 - z_b1)) at bearing 1 when the rotor sits centred).

With the bearings' axes turned (geometry.sensor_angle_deg, actuator_angle_deg) axis a is
probe a and the coil pair its PID drives: the readings are the probes' (turned back into
the machine's frame for the rotor's position), the recorded forces the machine's (the
kernel turned the AMB's rows out of the coils' axes), and F and X_b above are their
components along coil axis a, where the AMB's law is F_a = k_s X_a + k_i i_a. The weight
then shares out over each bearing's two coil pairs (twin.analysis.currents.weight_currents).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from twin.core.result import CURRENTS
from twin.core.state import (ALPHA, N_COMMON, OMEGA, R02, R12, R22, READ, SLIP_ANGLE, SLIP_HZ, THETA, T, X, Y,
                             compile_helpers)
from twin.effects import ALWAYS_ON, build_effects
from twin.effects.base import axes_params
from twin.effects.linear_terms import GainFactors
from twin.linear.model import axis_rotations

_FORCES = ("force.amb.bearing1.x", "force.amb.bearing1.y", "force.amb.bearing2.x", "force.amb.bearing2.y")


def gain_factors(effects: dict) -> np.ndarray:
    """The product of the effects' declared controller gain factors per axis (x1, y1, x2, y2)."""
    g = np.ones(4)
    for e in effects.values():
        for term in e.linear_part() if e.harmonic else []:
            if isinstance(term, GainFactors):
                g = g * np.asarray(term.factors, float)
    return g


def reading_additions(res, machine, effects: dict) -> np.ndarray:
    """What the reading laws of ``effects`` add to what the probes see (``reading_stage``
    "probe": a runout) at each sample, (4, N) m,
    each law evaluated on the record (time, angle, speed, acceleration, slip; the rotor's
    position from the readings)."""
    readers = [e for e in effects.values() if e.kind == "reading" and e.reading_stage == "probe"]
    out = np.zeros((4, len(res)))
    if not readers:
        return out
    at, n_x = {}, N_COMMON
    for name, e in effects.items():        # state offsets as the engine lays them out
        at[name] = n_x
        n_x += len(e.state_names)
    z1, z2 = machine["geometry"]["sensor1_z"], machine["geometry"]["sensor2_z"]
    r = res.displacements()
    R_s = turned_axes(machine)[0]
    r = r if R_s is None else R_s.T @ r   # the probes' readings in the machine's frame
    slope = (r[2:4] - r[0:2]) / (z2 - z1)
    centre = r[0:2] - z1 * slope
    w = res["speed_rpm"] * math.pi / 30
    alpha = np.gradient(w, res.t) if len(res) > 1 else np.zeros(len(res))
    slip = res["slip_hz"]
    slip_angle = math.pi * np.concatenate([[0.0], np.cumsum(0.5 * (slip[1:] + slip[:-1]) * np.diff(res.t))])
    x = np.zeros(n_x)
    f, dx = np.zeros((8, 4)), np.zeros(n_x)
    for e in readers:
        law, p = _callable(e.law), np.asarray(e.law_params(at), float)
        for i in range(len(res)):
            x[:] = 0.0
            x[T], x[THETA], x[OMEGA], x[ALPHA] = res.t[i], res["theta"][i], w[i], alpha[i]
            x[SLIP_HZ], x[SLIP_ANGLE] = slip[i], slip_angle[i]
            x[X], x[Y], x[R02], x[R12], x[R22] = centre[0, i], centre[1, i], slope[0, i], slope[1, i], 1.0
            law(x, p, f, dx)
            out[:, i] += x[READ:READ + 4]
    return out


def turned_axes(machine) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
    """The probes' and the coils' maps from the machine frame (twin.linear.model.axis_rotations),
    or (None, None) when no axis is turned: the readings are then used as they are."""
    return axis_rotations(machine) if axes_params(machine)[0] != 0.0 else (None, None)


@functools.lru_cache(maxsize=None)
def _callable(law):
    """The law compiled by numba (an interpreted law loop costs ~10 us a sample), or as it
    is; compiled once a law (the laws are module functions), not once a streamed block."""
    try:
        import numba
        compile_helpers()
        return numba.njit(error_model="numpy")(law)
    except Exception:   # noqa: BLE001 - numba missing, or a law it cannot compile: run it as Python
        return law


def control_currents(res, machine, names) -> dict[str, np.ndarray] | None:
    """The four control currents of a run of ``machine`` with the effects ``names`` (besides
    the always-on ones), A; None when the run did not record the AMB's forces."""
    if res is None or not all(c in res for c in _FORCES):
        return None
    effects = build_effects(machine, [n for n in names if n not in ALWAYS_ON])
    g = machine["geometry"]
    zs, zb = (g["sensor1_z"], g["sensor2_z"]), (g["bearing1_z"], g["bearing2_z"])
    R_s, R_a = turned_axes(machine)
    true = res.displacements() - reading_additions(res, machine, effects)   # the probes', less runout
    true = true if R_s is None else R_s.T @ true                            # in the machine's frame
    slope = (true[2:4] - true[0:2]) / (zs[1] - zs[0])
    gains = gain_factors(effects)

    def at_actuator(a):   # the rotor's displacement at bearing a // 2 along the machine's axis a % 2
        return true[a % 2] + (zb[a // 2] - zs[0]) * slope[a % 2]

    out = {}
    for a, name in enumerate(CURRENTS):
        if R_a is None:
            F, X_b = res[_FORCES[a]], at_actuator(a)
        else:   # the force and the displacement at the actuator plane along coil axis a
            b = 2 * (a // 2)
            u, v = R_a[a, b], R_a[a, b + 1]
            F = u * res[_FORCES[b]] + v * res[_FORCES[b + 1]]
            X_b = u * at_actuator(b) + v * at_actuator(b + 1)
        out[name] = gains[a] * (F - machine.k_s * X_b) / machine.k_i
    adding = res.meta.get("adds_current", [n for n, e in effects.items() if e.adds_current])
    for effect in adding:     # an amplifier's lag, a delay, an injected current: k_i times a change of current
        if f"force.{effect}.bearing1.x" in res:
            for a, name in enumerate(CURRENTS):
                rows = [res[f"force.{effect}.bearing{a // 2 + 1}.{axis}"] for axis in "xy"]
                along = rows[a % 2] if R_a is None else R_a[a, 2 * (a // 2)] * rows[0] + R_a[a, 2 * (a // 2) + 1] * rows[1]
                out[name] = out[name] + along / machine.k_i
    return out


def with_currents(res, machine, names):
    """``res`` with the control currents as channels (unchanged when they cannot be had)."""
    currents = control_currents(res, machine, names)
    return res if currents is None else res.with_channels(**currents)
