"""The effect plug-in interface and its registry.

An effect is one physical law of the catalogue (PHYSICS.md). It is *pure*: its ``law``
maps the time and the rotor state (the vector x, laid out below) to forces at axial
stations of the rotor (``kind = "force"``) or to additions to the probe readings
(``kind = "reading"``). The engine, not the effect, writes MuJoCo's applied forces: it
composes the laws of a run and compiles them into MuJoCo's control callback
(twin.kernel). An effect with internal states (the AMB controller) also writes their
time derivatives, which MuJoCo integrates inside each RK4 stage.
"""
from __future__ import annotations

import math
from abc import ABC
from dataclasses import dataclass
from typing import ClassVar

REGISTRY: dict[str, type["Effect"]] = {}
ALWAYS_ON = ("amb", "unbalance")


@dataclass(frozen=True)
class Param:
    default: float
    unit: str
    doc: str
    fit: bool = True          # adjusted by the diagnosis
    lo: float = -math.inf     # physical range, inclusive
    hi: float = math.inf
    angle: bool = False       # wraps modulo ``period``
    period: float = 2 * math.pi
    step: float = 0.1         # typical size of a fit step (initial simplex)


# The state vector x that every law reads (indices; SI units):
# t s; x, y, z centre of gravity m; r02, r12, r22 the spin axis (r02, r12 = slopes dX/dz,
# dY/dz for small tilt); theta rotor angle from the keyphasor mark rad; omega spin speed
# rad/s; alpha d(omega)/dt rad/s^2; slip_angle pi * int slip_hz dt rad; slip_hz field minus
# shaft frequency Hz; reading x1, y1, x2, y2, z the probe readings m (reading laws add to
# them); then the internal states of the effects, each at its offset ``at[name]``.
T, X, Y, Z, R02, R12, R22, THETA, OMEGA, ALPHA, SLIP_ANGLE, SLIP_HZ = range(12)
READ = 12
N_COMMON = READ + 5


def helper(fn):
    """Mark a function that laws call: compiled with numba where numba is installed (the
    engine compiles the laws themselves, see twin.kernel)."""
    try:
        import numba
    except ImportError:
        return fn
    return numba.njit(error_model="numpy")(fn)


@helper
def station(x, zeta):
    """Radial displacement (X, Y) of the rotor axis at axial station zeta, m."""
    return x[X] + zeta * x[R02], x[Y] + zeta * x[R12]


class Effect(ABC):
    """One catalogue effect. Subclasses set the class attributes and the laws they have."""

    name: ClassVar[str]
    kind: ClassVar[str] = "force"            # "force", "reading" or "contact"
    params: ClassVar[dict[str, Param]] = {}
    requires: ClassVar[tuple[str, ...]] = ()
    planes: ClassVar[tuple[str, ...]] = ()    # labels of the stations force() returns
    state_names: ClassVar[tuple[str, ...]] = ()
    preload_states: ClassVar[tuple[str, ...]] = ()   # integrators the engine presets to carry gravity
    harmonic: ClassVar[bool] = False   # has a linear/harmonic form (linearize, harmonic_*) for fast fits
    signature: ClassVar[str] = ""      # what the effect looks like, in a vibration engineer's words
    fit_grid: ClassVar[dict[str, tuple]] = {}            # starting values of the fit, per parameter
    complex_pairs: ClassVar[tuple[tuple[str, str], ...]] = ()  # (a, psi): output linear in a e^{j psi}

    def __init__(self, machine, values: dict[str, float] | None = None, others: dict | None = None):
        self.machine = machine
        self.p = {k: v.default for k, v in self.params.items()}
        self.p.update(values or {})
        self.others = others or {}

    @classmethod
    def min_record_s(cls, f_rot_hz: float, f_slip_hz: float) -> float:
        """Shortest record, s, that can hold this effect's signature (default: ten revolutions)."""
        return 10.0 / f_rot_hz

    # the law ----------------------------------------------------------------
    #: ``law(x, p, f, dx)``, a plain function in the subset of Python that numba compiles
    #: (scalars, loops, math, numpy arrays). x: the state vector (see the layout above).
    #: p: this effect's numbers, from ``law_params``. A force law fills f, one row
    #: (zeta m, F_x N, F_y N, F_z N) per plane of ``planes``, world frame; a reading law
    #: adds to x[READ:READ + 4]; an effect with states writes their rates to dx at its
    #: offset. Set it with ``law = staticmethod(function)``.
    law: ClassVar = None

    def law_params(self, at: dict[str, int]) -> list[float]:
        """The numbers ``law`` reads as p; ``at[name]`` is where effect ``name``'s states start in x."""
        return []

    # linear / harmonic description (see twin.linear) ---------------------------
    def linearize(self, lm) -> None:
        """Add this effect's linear, time-invariant part to the linear model ``lm``."""

    def __repr__(self):
        return f"{type(self).__name__}({self.p})"


def register(cls: type[Effect]) -> type[Effect]:
    """Class decorator: make an effect known under its catalogue name."""
    if cls.name in REGISTRY and REGISTRY[cls.name] is not cls:
        raise ValueError(f"effect {cls.name!r} is already registered by {REGISTRY[cls.name].__module__}")
    REGISTRY[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


def lookup(name: str) -> type[Effect]:
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown effect {name!r}; valid effects: {', '.join(sorted(REGISTRY))}") from None


def check_effect_params(name: str, values: dict, where: str = "") -> dict[str, float]:
    """Validate parameters of effect ``name``; raise ValueError naming the key and the range."""
    from twin.machine import MachineError

    cls = lookup(name)
    where = where or name
    out = {}
    for k, v in values.items():
        if k not in cls.params:
            valid = ", ".join(cls.params) or "none"
            raise MachineError(f"unknown key {where}.{k} = {v!r}; valid parameters of {name}: {valid}")
        spec = cls.params[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise MachineError(f"{where}.{k} = {v!r}: expected a number in [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        if not spec.lo <= v <= spec.hi:
            raise MachineError(f"{where}.{k} = {v!r}: out of range, allowed [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        out[k] = float(v)
    return out


def build_effects(machine, names, always_on=ALWAYS_ON) -> dict[str, Effect]:
    """Instantiate the named effects (plus the always-on ones), with the machine's parameters.

    Effects come out in dependency order, so that an effect sees the ones it requires.
    """
    wanted = list(dict.fromkeys([*always_on, *names]))
    for n in wanted:
        lookup(n)
        for r in REGISTRY[n].requires:
            if r not in wanted:
                raise ValueError(f"effect {n!r} needs {r!r}; add it: --effects {','.join([*wanted, r][len(always_on):])}")
    built: dict[str, Effect] = {}
    pending = list(wanted)
    while pending:
        for n in pending:
            cls = REGISTRY[n]
            if all(r in built for r in cls.requires):
                built[n] = cls(machine, machine.effects.get(n, {}), {r: built[r] for r in cls.requires})
                pending.remove(n)
                break
    return built
