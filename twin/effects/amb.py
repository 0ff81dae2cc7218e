"""Active magnetic bearings: one PID per axis on the non-collocated probe reading.

F = k_s X_b + k_i i_c  (paper eq12, linearised about the centred, biased state)
i_c = -K_a K_c [e + (1/T_i) int e dt + T_d e_f'],  e = K_t x_s,  e_f' = s/(1 + tau_d s) e
Internal states per axis: the integral I = int e dt (V s) and the filter state w (V)
with dw/dt = (e - w)/tau_d, so that e_f' = (e - w)/tau_d.
Axes: x1, y1, x2, y2 (radial, bearings 1 and 2) and z (the axial bearing, an assumed
PID with the same gains at the centre of gravity).
"""
from twin.effects.base import Effect, register

AXES = ("x1", "y1", "x2", "y2", "z")


def pid_constants(machine) -> tuple[float, float, float, float, float]:
    """(K_t V/m, K_a K_c A/V, 1/T_i 1/s, T_d s, tau_d s) of the reference controller."""
    c = machine["controller"]
    return (c["sensor_gain"], c["amplifier_gain"] * c["gain"], 1.0 / c["reset_time"],
            c["prediction_time"], c["derivative_time_constant"])


def pid_bracket(e: float, integral: float, w: float, inv_ti: float, t_d: float, tau_d: float) -> float:
    """e + I/T_i + T_d (e - w)/tau_d, V: the PID's input to the gain K_a K_c."""
    return e + integral * inv_ti + t_d * (e - w) / tau_d


@register
class AMB(Effect):
    name = "amb"
    harmonic = True
    planes = ("bearing1", "bearing2", "axial")
    state_names = tuple(f"{k}_{a}" for a in AXES for k in ("int", "filt"))
    preload_states = tuple(f"int_{a}" for a in AXES)

    def __init__(self, machine, values=None, others=None):
        super().__init__(machine, values, others)
        g = machine["geometry"]
        self.z_b = (g["bearing1_z"], g["bearing2_z"])
        self.k_s, self.k_i = machine.k_s, machine.k_i
        self.K_t, self.K_ac, self.inv_ti, self.t_d, self.tau_d = pid_constants(machine)

    def currents(self, s):
        """Control currents i_c of the five axes, A."""
        st, r = s.states["amb"], s.reading
        K_t, K, inv_ti, t_d, tau_d = self.K_t, self.K_ac, self.inv_ti, self.t_d, self.tau_d
        return [-K * pid_bracket(K_t * r[a], st[2 * a], st[2 * a + 1], inv_ti, t_d, tau_d) for a in range(5)]

    def force(self, s):
        i = self.currents(s)
        k_s, k_i = self.k_s, self.k_i
        x1, y1 = s.at(self.z_b[0])
        x2, y2 = s.at(self.z_b[1])
        return ((self.z_b[0], k_s * x1 + k_i * i[0], k_s * y1 + k_i * i[1], 0.0),
                (self.z_b[1], k_s * x2 + k_i * i[2], k_s * y2 + k_i * i[3], 0.0),
                (0.0, 0.0, 0.0, k_s * s.z + k_i * i[4]))

    def derivatives(self, s):
        st, r, K_t, tau_d = s.states["amb"], s.reading, self.K_t, self.tau_d
        out = []
        for a in range(5):
            e = K_t * r[a]
            out += (e, (e - st[2 * a + 1]) / tau_d)
        return out

    def linearize(self, lm):
        lm.set_amb(self.z_b, self.k_s, self.k_i, self.K_t, self.K_ac, self.inv_ti, self.t_d, self.tau_d)
