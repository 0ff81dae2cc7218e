"""Unbalanced magnetic pull of the two-pole induction motor (paper eqs 1-15).

The pull's axis u = (cos theta_s, sin theta_s) turns at omega_s = omega + pi f_slip,
theta_s = field_angle + theta_r + pi int f_slip dt (t = 0 at the record's start).
F = k (u . d) u at the motor plane, k = scale * k_m, d the rotor axis displacement there.
"""
import math

from twin.effects.base import SLIP_ANGLE, THETA, Effect, Param, helper, register, station
from twin.effects.linear_terms import TurningPull


@helper
def pull_along_axis(x, k, z_m, field_angle):
    """(cos theta_s, sin theta_s, k (u . d)): the pull's axis and its force along it, N."""
    th = field_angle + x[THETA] + x[SLIP_ANGLE]
    c, sn = math.cos(th), math.sin(th)
    dx_m, dy_m = station(x, z_m)
    return c, sn, k * (c * dx_m + sn * dy_m)


def ump_law(x, p, f, dx):
    """p = (k N/m, z_m m, field_angle rad): F = k (u . d) u (paper eq15)."""
    c, sn, fu = pull_along_axis(x, p[0], p[1], p[2])
    f[0, 0], f[0, 1], f[0, 2] = p[1], fu * c, fu * sn


@register
class UMP(Effect):
    name = "ump"
    signature = "the motor's magnetic pull"
    planes = ("motor",)
    params = {
        "scale": Param(1.0, "1", "multiplies k_m of the motor data", lo=0.0, hi=20.0, step=0.2),
        # the pull has no sign (u and -u pull alike), so the angle counts modulo pi
        "field_angle": Param(0.0, "rad", "pull axis angle theta_s0 at t = 0", angle=True, period=math.pi,
                             step=0.4),
    }
    quantities = {"scale": "the pull's strength", "field_angle": "the pull axis angle"}
    fit_grid = {"scale": (0.6, 1.5), "field_angle": tuple(k * math.pi / 4 for k in range(4))}
    law = staticmethod(ump_law)

    @classmethod
    def min_record_s(cls, f_rot_hz, f_slip_hz):
        """One beat period, 1/f_slip: the pull beats against the unbalance at f_slip."""
        return 1.0 / f_slip_hz if f_slip_hz > 0 else float("inf")

    def __init__(self, machine, values=None, others=None):
        super().__init__(machine, values, others)
        self.z_m = machine["geometry"]["motor_z"]
        self.k = self.p["scale"] * machine.k_m

    def law_params(self, at):
        return [self.k, self.z_m, self.p["field_angle"]]

    def linear_part(self):
        """The plain pull, k_c = k (ump_eddy adds a factor)."""
        return [TurningPull(self.z_m, complex(self.k), self.p["field_angle"])]
