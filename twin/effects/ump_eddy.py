"""Rotor-cage currents react on the pull (Arkkio): k_m -> k_m / (1 + j x), x = 2 pi f_slip tau_r.

The magnitude falls as 1/sqrt(1 + x^2) and the force turns back from u by atan(x).
As a force law this is the correction to ``ump``: (1/(1 + j x) - 1) k (u . d) u.
"""
import math

from twin.effects.base import SLIP_HZ, Effect, Param, register
from twin.effects.linear_terms import PullFactor
from twin.effects.ump import pull_along_axis


def ump_eddy_law(x, p, f, dx):
    """p = (k N/m, z_m m, field_angle rad, tau_r s): (1/(1 + j xi) - 1) k (u . d) u."""
    c, sn, fu = pull_along_axis(x, p[0], p[1], p[2])
    xi = 2 * math.pi * x[SLIP_HZ] * p[3]
    gr, gi = -xi * xi / (1 + xi * xi), -xi / (1 + xi * xi)    # 1/(1 + j xi) - 1
    f[0, 0], f[0, 1], f[0, 2] = p[1], fu * (gr * c - gi * sn), fu * (gr * sn + gi * c)


@register
class UMPEddy(Effect):
    name = "ump_eddy"
    signature = "the motor's pull, weakened and turned back by rotor-cage currents"
    requires = ("ump",)
    planes = ("motor",)
    params = {"tau": Param(0.1, "s", "rotor-cage time constant tau_r", lo=0.0, hi=100.0, step=0.5)}
    fit_grid = {"tau": (0.3, 1.0, 3.0, 10.0)}
    quantities = {"tau": "the rotor cage's time constant"}
    law = staticmethod(ump_eddy_law)

    @classmethod
    def min_record_s(cls, f_rot_hz, f_slip_hz):
        """One beat period, 1/f_slip: the pull beats against the unbalance at f_slip."""
        return 1.0 / f_slip_hz if f_slip_hz > 0 else float("inf")

    def factor(self, slip_hz: float) -> complex:
        """1/(1 + j x), x = 2 pi f_slip tau."""
        return 1.0 / complex(1.0, 2 * math.pi * slip_hz * self.p["tau"])

    def law_params(self, at):
        ump = self.others["ump"]
        return [ump.k, ump.z_m, ump.p["field_angle"], self.p["tau"]]

    def linear_part(self):
        return [PullFactor(self.factor)]
