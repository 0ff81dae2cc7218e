"""Rotor unbalance at the two planes of the machine file (paper T4).

F_x + j F_y = (omega^2 - j domega/dt) U e^{j theta_r}  (PHYSICS.md), U = U_x + j U_y in kg m,
given in the rotor-fixed frame whose angle is zero at the keyphasor mark.
"""
import math

from twin.effects.base import ALPHA, OMEGA, THETA, Effect, Param, register
from twin.effects.linear_terms import SpinForce


def unbalance_law(x, p, f, dx):
    """p = (zeta m, Re U, Im U kg m) per plane."""
    c, sn = math.cos(x[THETA]), math.sin(x[THETA])
    w2, al = x[OMEGA] * x[OMEGA], x[ALPHA]
    for j in range(2):
        ur, ui = p[3 * j + 1], p[3 * j + 2]
        a, b = ur * c - ui * sn, ur * sn + ui * c     # Re, Im of U e^{j theta}
        f[j, 0], f[j, 1], f[j, 2] = p[3 * j], w2 * a + al * b, w2 * b - al * a


@register
class Unbalance(Effect):
    name = "unbalance"
    planes = ("plane1", "plane2")
    params = {"scale": Param(1.0, "1", "multiplies the machine's unbalance", fit=False, lo=0.0)}
    law = staticmethod(unbalance_law)

    def __init__(self, machine, values=None, others=None):
        super().__init__(machine, values, others)
        u = machine["unbalance"]
        sc = self.p["scale"]
        self.z = (u["plane1_z"], u["plane2_z"])
        self.U = (machine.unbalance_kgm(1) * sc, machine.unbalance_kgm(2) * sc)

    def law_params(self, at):
        return [v for z, U in zip(self.z, self.U) for v in (z, U.real, U.imag)]

    def linear_part(self):
        """At each plane, F_x + j F_y = omega^2 U e^{j theta_r} (the steady part, domega/dt = 0)."""
        return [SpinForce(z, U) for z, U in zip(self.z, self.U)]
