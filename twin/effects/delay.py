"""A delay of the loop: the coils' current follows the controller's command tau later
(docs/physics.md catalogue): a digital controller's computation and conversion time, a
filter's group delay. With a digital controller tau may be whole and fractional samples
(a one-sample delay is delay_s = 1/controller.sample_rate_hz).

The linear part is exact, H(s) = e^{-s tau} on the loop's current path (``LoopLag``). The
force law integrates the delay in its second-order Pade form,
    H(s) ~ (1 - s tau/2 + (s tau)^2/12) / (1 + s tau/2 + (s tau)^2/12) = 1 - s tau / D(s),
with two states per axis, z1' = z2, z2' = (u - z1 - (tau/2) z2)/(tau^2/12), so that
y = u - tau z2 (its phase is e^{-j nu tau}'s within 1e-3 rad up to nu tau = 1). The delayed
signal u is the coils' current: the amplifier's (amplifier_lag) when the run has one, else
the AMB's command; the force is the difference, k_i (y - u) = -k_i tau z2.
"""
from twin.effects.amb import pid_bracket
from twin.effects.amplifier_lag import RADIAL, pid_law_params
from twin.effects.base import READ, Effect, Param, register
from twin.effects.linear_terms import LoopLag


def delay_law(x, p, f, dx):
    """p = (the AMB's numbers as amplifier_lag's p[0:9], own offset, tau s, the amplifier's
    states' offset or -1)."""
    k_i, K, K_t, inv_ti, t_d, tau_d = p[2], p[3], p[4], p[5], p[6], p[7]
    amb, own, tau, amp = int(p[8]), int(p[9]), p[10], int(p[11])
    f[0, 0], f[1, 0] = p[0], p[1]
    a1, a2 = 0.5 * tau, tau * tau / 12.0
    for a in range(RADIAL):
        if amp >= 0:
            u = x[amp + a]
        else:
            u = -K * pid_bracket(K_t * x[READ + a], x[amb + 2 * a], x[amb + 2 * a + 1], inv_ti, t_d, tau_d)
        z1, z2 = x[own + 2 * a], x[own + 2 * a + 1]
        dx[own + 2 * a] = z2
        dx[own + 2 * a + 1] = (u - z1 - a1 * z2) / a2
        f[a // 2, 1 + a % 2] = -k_i * tau * z2


@register
class Delay(Effect):
    name = "delay"
    signature = "a delay in the loop: phase lost in proportion to frequency"
    seen_in = ("frequency_response",)
    follower_states = True
    requires = ("amb",)
    planes = ("bearing1", "bearing2")
    state_names = tuple(f"{k}_{a}" for a in ("x1", "y1", "x2", "y2") for k in ("z1", "z2"))
    actuator_frame = True
    adds_current = True
    params = {
        "delay_s": Param(100e-6, "s", "the loop's delay from the probe's sample to the coils' current",
                         lo=0.0, hi=5e-3, step=20e-6),
    }
    quantities = {"delay_s": "the loop's delay"}
    fit_grid = {"delay_s": (50e-6, 150e-6)}
    law = staticmethod(delay_law)

    def law_params(self, at):
        return [*pid_law_params(self.others["amb"], at), at[self.name], self.p["delay_s"],
                at.get("amplifier_lag", -1)]

    def linear_part(self):
        return [LoopLag("current", "dead_time", self.p["delay_s"])]
