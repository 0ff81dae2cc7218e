"""The probe electronics' bandwidth: each radial probe's signal follows the rotor's
displacement (and the probe track's runout) through a first-order lag (docs/physics.md
catalogue), r_out = r / (1 + s/omega_p), omega_p = 2 pi bandwidth_hz. The controller acts
on r_out and the record holds it, as a DAQ on the probe electronics' output does.

A reading law with one state per probe, dr_out/dt = omega_p (r - r_out), run after the
other reading laws (``reading_stage``). Its linear part is the lag on the loop's reading
path (``LoopLag``).
"""
import math

from twin.effects.base import READ, Effect, Param, register
from twin.effects.linear_terms import LoopLag

PROBES = 4      # x1, y1, x2, y2


def sensor_lag_law(x, p, f, dx):
    """p = (own offset, omega_p rad/s): the readings x[READ:READ + 4] become the lagged ones."""
    own, rate = int(p[0]), p[1]
    for a in range(PROBES):
        dx[own + a] = rate * (x[READ + a] - x[own + a])
        x[READ + a] = x[own + a]


@register
class SensorLag(Effect):
    name = "sensor_lag"
    kind = "reading"
    signature = "probe electronics slower than ideal: the loop's phase falls at high frequency"
    seen_in = ("frequency_response",)
    follower_states = True
    reading_stage = "electronics"
    state_names = tuple(f"r_{a}" for a in ("x1", "y1", "x2", "y2"))
    params = {
        "bandwidth_hz": Param(5000.0, "Hz", "the probe electronics' bandwidth (first order, -3 dB)",
                              lo=10.0, hi=1e6, step=500.0),
    }
    quantities = {"bandwidth_hz": "the probes' bandwidth"}
    fit_grid = {"bandwidth_hz": (2000.0, 5000.0, 15000.0)}
    law = staticmethod(sensor_lag_law)

    @property
    def rate(self) -> float:
        """omega_p, rad/s."""
        return 2 * math.pi * self.p["bandwidth_hz"]

    def law_params(self, at):
        return [at[self.name], self.rate]

    def linear_part(self):
        return [LoopLag("reading", "first_order", self.rate)]
