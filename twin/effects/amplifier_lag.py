"""The current amplifier's bandwidth: each radial coil pair's current follows the
controller's command through a first-order lag (docs/physics.md catalogue),

    i_coil = i_c / (1 + s/omega_a),   omega_a = 2 pi bandwidth_hz,

instead of the AMB law's ideal amplifier (i_coil = i_c). As a force law this is the
difference from the AMB's force, k_i (i_coil - i_c), with one state per axis, the coil
current, di_coil/dt = omega_a (i_c - i_coil); the command i_c is the AMB's (its PID bracket
on the probe reading, twin.effects.amb) at the nominal gains. Its linear part is the lag on
the loop's current path (``LoopLag``), which the linear model, the sensitivity and the
harmonic steady state multiply in.
"""
import math

from twin.effects.amb import pid_bracket
from twin.effects.base import READ, Effect, Param, register
from twin.effects.linear_terms import LoopLag

RADIAL = 4      # the axes x1, y1, x2, y2 (the axial bearing's amplifier is left ideal)


def amplifier_lag_law(x, p, f, dx):
    """p = (z_b1, z_b2 m, k_i N/A, K_a K_c A/V, K_t V/m, 1/T_i 1/s, T_d s, tau_d s, amb offset,
    own offset, omega_a rad/s)."""
    k_i, K, K_t, inv_ti, t_d, tau_d = p[2], p[3], p[4], p[5], p[6], p[7]
    amb, own, rate = int(p[8]), int(p[9]), p[10]
    f[0, 0], f[1, 0] = p[0], p[1]
    for a in range(RADIAL):
        command = -K * pid_bracket(K_t * x[READ + a], x[amb + 2 * a], x[amb + 2 * a + 1], inv_ti, t_d, tau_d)
        coil = x[own + a]
        dx[own + a] = rate * (command - coil)
        f[a // 2, 1 + a % 2] = k_i * (coil - command)


def pid_law_params(amb, at) -> list[float]:
    """The AMB's numbers a law that recomputes its command takes first (``amplifier_lag_law``'s
    p[0:9]): z_b1, z_b2, k_i, K_a K_c, K_t, 1/T_i, T_d, tau_d, the AMB states' offset."""
    return [*amb.z_b, amb.k_i, amb.K_ac, amb.K_t, amb.inv_ti, amb.t_d, amb.tau_d, at["amb"]]


@register
class AmplifierLag(Effect):
    name = "amplifier_lag"
    signature = "a current amplifier slower than ideal: the loop's phase falls at high frequency"
    seen_in = ("frequency_response",)
    follower_states = True
    requires = ("amb",)
    planes = ("bearing1", "bearing2")
    state_names = tuple(f"i_{a}" for a in ("x1", "y1", "x2", "y2"))
    actuator_frame = True     # the rows are along the coil pairs, as the AMB's
    adds_current = True       # the rows are k_i times a change of the coils' current
    params = {
        "bandwidth_hz": Param(1500.0, "Hz", "the current amplifier's bandwidth (first order, -3 dB)",
                              lo=10.0, hi=1e6, step=200.0),
    }
    quantities = {"bandwidth_hz": "the amplifier's bandwidth"}
    fit_grid = {"bandwidth_hz": (800.0, 2000.0, 5000.0)}
    law = staticmethod(amplifier_lag_law)

    @property
    def rate(self) -> float:
        """omega_a, rad/s."""
        return 2 * math.pi * self.p["bandwidth_hz"]

    def law_params(self, at):
        return [*pid_law_params(self.others["amb"], at), at[self.name], self.rate]

    def linear_part(self):
        return [LoopLag("current", "first_order", self.rate)]
