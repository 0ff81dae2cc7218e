"""Unequal suspension of the two axes: bearing j has controller gain K_c (1 - delta_j)
on x and K_c (1 + delta_j) on y (PHYSICS.md catalogue).

As a force law this is the difference from the nominal AMB force:
dF = k_i * (-K_a K_c) * (-/+ delta_j) * PID bracket of that axis.
"""
from twin.effects.amb import pid_bracket
from twin.effects.base import Effect, Param, register


@register
class Anisotropy(Effect):
    name = "anisotropy"
    harmonic = True
    signature = "unequal suspension of the x and y axes"
    fit_grid = {"delta1": (-0.1, 0.0, 0.1), "delta2": (-0.1, 0.0, 0.1)}
    requires = ("amb",)
    planes = ("bearing1", "bearing2")
    params = {
        "delta1": Param(0.0, "1", "relative gain split of bearing 1 (x softer for delta > 0)", lo=-0.9, hi=0.9, step=0.03),
        "delta2": Param(0.0, "1", "relative gain split of bearing 2", lo=-0.9, hi=0.9, step=0.03),
    }

    def gain_factors(self) -> tuple[float, float, float, float]:
        """Controller gain factors of the axes x1, y1, x2, y2."""
        d1, d2 = self.p["delta1"], self.p["delta2"]
        return (1 - d1, 1 + d1, 1 - d2, 1 + d2)

    def force(self, s):
        amb = self.others["amb"]
        st, r = s.states["amb"], s.reading
        f = self.gain_factors()
        dF = []
        for a in range(4):
            br = pid_bracket(amb.K_t * r[a], st[2 * a], st[2 * a + 1], amb.inv_ti, amb.t_d, amb.tau_d)
            dF.append(-amb.k_i * amb.K_ac * (f[a] - 1.0) * br)
        return ((amb.z_b[0], dF[0], dF[1], 0.0), (amb.z_b[1], dF[2], dF[3], 0.0))

    def linearize(self, lm):
        lm.scale_gains(self.gain_factors())
