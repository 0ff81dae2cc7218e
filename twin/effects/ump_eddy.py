"""Rotor-cage currents react on the pull (Arkkio): k_m -> k_m / (1 + j x), x = 2 pi f_slip tau_r.

The magnitude falls as 1/sqrt(1 + x^2) and the force turns back from u by atan(x).
As a force law this is the correction to ``ump``: (1/(1 + j x) - 1) k (u . d) u.
"""
import cmath
import math

from twin.effects.base import Effect, Param, register


@register
class UMPEddy(Effect):
    name = "ump_eddy"
    harmonic = True
    signature = "the motor's pull, weakened and turned back by rotor-cage currents"
    requires = ("ump",)
    planes = ("motor",)
    params = {"tau": Param(0.1, "s", "rotor-cage time constant tau_r", lo=0.0, hi=100.0, step=0.5)}
    fit_grid = {"tau": (0.3, 1.0, 3.0, 10.0)}

    @classmethod
    def min_record_s(cls, f_rot_hz, f_slip_hz):
        """One beat period, 1/f_slip: the pull beats against the unbalance at f_slip."""
        return 1.0 / f_slip_hz if f_slip_hz > 0 else float("inf")

    def factor(self, slip_hz: float) -> complex:
        """1/(1 + j x), x = 2 pi f_slip tau."""
        return 1.0 / complex(1.0, 2 * math.pi * slip_hz * self.p["tau"])

    def force(self, s):
        ump = self.others["ump"]
        th = ump.axis_angle(s)
        u = cmath.exp(1j * th)
        x, y = s.at(ump.z_m)
        f = ump.k * (u.real * x + u.imag * y) * (self.factor(s.slip_hz) - 1.0) * u
        return ((ump.z_m, f.real, f.imag, 0.0),)

    def linearize(self, lm):
        lm.ump_factor = self.factor
