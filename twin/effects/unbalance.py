"""Rotor unbalance at the two planes of the machine file (paper T4).

F_x + j F_y = (omega^2 - j domega/dt) U e^{j theta_r}  (PHYSICS.md), U = U_x + j U_y in kg m,
given in the rotor-fixed frame whose angle is zero at the keyphasor mark.
"""
import math

from twin.effects.base import Effect, Param, register


@register
class Unbalance(Effect):
    name = "unbalance"
    harmonic = True
    planes = ("plane1", "plane2")
    params = {"scale": Param(1.0, "1", "multiplies the machine's unbalance", fit=False, lo=0.0)}

    def __init__(self, machine, values=None, others=None):
        super().__init__(machine, values, others)
        u = machine["unbalance"]
        sc = self.p["scale"]
        self.z = (u["plane1_z"], u["plane2_z"])
        self.U = (machine.unbalance_kgm(1) * sc, machine.unbalance_kgm(2) * sc)

    def force(self, s):
        c, sn = math.cos(s.theta), math.sin(s.theta)
        w2, al = s.omega * s.omega, s.alpha
        out = []
        for z, U in zip(self.z, self.U):
            a = U.real * c - U.imag * sn     # Re(U e^{j theta})
            b = U.real * sn + U.imag * c     # Im(U e^{j theta})
            out.append((z, w2 * a + al * b, w2 * b - al * a, 0.0))
        return tuple(out)

    def harmonic_forces(self):
        """Complex-coordinate forces per unit omega^2 at +1X: [(zeta m, U kg m)]."""
        return list(zip(self.z, self.U))
