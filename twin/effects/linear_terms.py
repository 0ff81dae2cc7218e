"""The vocabulary in which an effect declares its linear part (``Effect.linear_part``).

The linear model (twin.linear.model) and the harmonic steady state (twin.linear.harmonic)
sum these declarations, whichever effect made them. Conventions: complex coordinates
z = x + j y of the inertial frame, theta_r the rotor angle, (X, Y) the displacement of
the rotor axis at station z (m from the centre of gravity), forces N.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Suspension:
    """The magnetic bearings, the base every linear model needs (exactly one).

    F = k_s X_b + k_i i_c at the two bearing stations z_b (m), with the PID current
    i_c = -K_a K_c [e + I/T_i + T_d (e - w)/tau_d] on the probe reading e = K_t x_s
    (twin.effects.amb). Units: k_s N/m, k_i N/A, K_t V/m, K_ac = K_a K_c A/V,
    inv_ti = 1/T_i 1/s, t_d = T_d s, tau_d s.

    ``sample_rate_hz`` > 0: the controller is digital, as twin.sim.kernel's ``_tick`` runs
    it: every T = 1/sample_rate_hz the reading is sampled, I and w are stepped by Tustin's
    rule and the current is held until the next sample (zero-order hold). 0: the
    continuous law."""
    z_b: tuple[float, float]
    k_s: float
    k_i: float
    K_t: float
    K_ac: float
    inv_ti: float
    t_d: float
    tau_d: float
    sample_rate_hz: float = 0.0


@dataclass(frozen=True)
class GainFactors:
    """Factors on the controller gain K_a K_c of the axes (x1, y1, x2, y2); several multiply."""
    factors: tuple[float, float, float, float]


@dataclass(frozen=True)
class Stiffness:
    """A stiffness at station z: F = -K (X, Y), K = ((k_xx, k_xy), (k_yx, k_yy)) N/m.

    The sign is the literature's: a cross-coupled k_xy = -k_yx > 0 drives forward whirl."""
    z: float
    K: tuple[tuple[float, float], tuple[float, float]]


#: the shaft orders the harmonic steady state and its evaluator carry (1X, 2X, 3X): every
#: line locked to the rotor angle, and so the probe runout's harmonics
SHAFT_ORDERS = (1, 2, 3)


def check_order(term) -> None:
    """A term locked to the rotor angle must sit at one of SHAFT_ORDERS."""
    if term.order not in SHAFT_ORDERS:
        raise ValueError(f"{type(term).__name__} at order {term.order!r}: the harmonic model carries the shaft "
                         f"orders {', '.join(map(str, SHAFT_ORDERS))}; give the effect no linear part (it is then "
                         "fitted by MuJoCo runs) for other orders")


@dataclass(frozen=True)
class SpinForce:
    """A force at station z locked to the rotor angle and growing as the spin squared:
    F_x + j F_y = omega^2 U e^{j order theta_r}, U kg m (the unbalance, order 1)."""
    z: float
    U: complex
    order: int = 1

    def __post_init__(self):
        check_order(self)


@dataclass(frozen=True)
class ReadingAtOrder:
    """An addition to the probe readings (x1, y1, x2, y2): Re(R e^{j order theta_r}), R m.
    The controller acts on it like on the displacement it reads."""
    order: int
    R: tuple[complex, complex, complex, complex]

    def __post_init__(self):
        check_order(self)


@dataclass(frozen=True)
class TurningPull:
    """A pull along the axis u = e^{j theta_s} that turns with the motor's field,
    theta_s = field_angle + theta_r + pi int f_slip dt: F = k_c (u . d) u at station z,
    d = (X, Y) there; k_c N/m (a negative stiffness along u), complex once a
    ``PullFactor`` turns the force.

    In complex coordinates F = k_c d / 2 + k_c conj(d) e^{2 j theta_s} / 2: the first
    part is time-invariant and enters the linear model; the second, turning at twice
    the field's speed omega + pi f_slip, couples the harmonic steady state's lines."""
    z: float
    k_c: complex
    field_angle: float


@dataclass(frozen=True)
class PullFactor:
    """Multiplies the k_c of every ``TurningPull`` by ``of_slip(f_slip Hz)`` (complex)."""
    of_slip: Callable[[float], complex]


#: the two paths of a radial loop a LoopLag can sit on
LOOP_PATHS = ("current", "reading")


@dataclass(frozen=True)
class LoopLag:
    """A dynamic element on one path of every radial loop, as a factor of the Laplace
    variable s: on ``path`` "current", between the controller's command and the coils'
    current (the current amplifier's bandwidth, the loop's delay); on "reading", between the
    probe and the controller's input (the probe electronics' bandwidth), which a probe's
    runout passes through too.

    ``kind`` "first_order": H(s) = 1/(1 + s/rate), ``value`` = rate rad/s (2 pi bandwidth);
    "dead_time": H(s) = e^{-s tau}, ``value`` = tau s. Several on one path multiply."""
    path: str
    kind: str
    value: float

    def __post_init__(self):
        if self.path not in LOOP_PATHS or self.kind not in ("first_order", "dead_time"):
            raise ValueError(f"LoopLag on {self.path!r} of kind {self.kind!r}: the paths are {LOOP_PATHS}, "
                             "the kinds first_order and dead_time")

    def factor(self, s):
        """H(s) at the Laplace variable(s) s (complex array): 1 for a zero value."""
        s = np.asarray(s, complex)
        if self.value == 0.0:
            return np.ones_like(s)
        if self.kind == "dead_time":
            return np.exp(-s * self.value)
        return 1.0 / (1.0 + s / self.value)

    @property
    def fastest_rate(self) -> float:
        """rad/s: the fastest pole its time-domain law adds (a delay's by its Pade form, 2 sqrt(3)/tau)."""
        if self.value == 0.0:
            return 0.0
        return 2 * math.sqrt(3) / self.value if self.kind == "dead_time" else self.value


Term = Suspension | GainFactors | Stiffness | SpinForce | ReadingAtOrder | TurningPull | PullFactor | LoopLag
