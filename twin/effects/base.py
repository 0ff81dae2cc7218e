"""The effect plug-in interface and its registry.

An effect is one physical law of the catalogue (docs/physics.md). It is *pure*: its ``law``
maps the time and the rotor state (the vector x, laid out below) to forces at axial
stations of the rotor (``kind = "force"``) or to additions to the probe readings
(``kind = "reading"``). The engine, not the effect, writes MuJoCo's applied forces: it
composes the laws of a run and compiles them into MuJoCo's control callback
(twin.sim.kernel). An effect with internal states (the AMB controller) also writes their
time derivatives, which MuJoCo integrates inside each RK4 stage.
"""
from __future__ import annotations

import math
from abc import ABC
from typing import ClassVar

from twin.core.catalogue import (ALWAYS_ON, REGISTRY, Param, check_effect_params, lookup,  # noqa: F401
                                 register, unregister)
from twin.core.errors import UsageError
from twin.core.state import (ALPHA, N_COMMON, OMEGA, R02, R12, R22, READ, SLIP_ANGLE,  # noqa: F401
                             SLIP_HZ, THETA, X, Y, Z, T, compile_helpers, helper, station)
from twin.effects.linear_terms import Term


class Effect(ABC):
    """One catalogue effect. Subclasses set the class attributes and the laws they have."""

    name: ClassVar[str]
    kind: ClassVar[str] = "force"            # "force", "reading" or "contact"
    params: ClassVar[dict[str, Param]] = {}
    requires: ClassVar[tuple[str, ...]] = ()
    planes: ClassVar[tuple[str, ...]] = ()    # labels of the stations force() returns
    state_names: ClassVar[tuple[str, ...]] = ()
    preload_states: ClassVar[tuple[str, ...]] = ()   # integrators the engine presets to carry gravity
    harmonic: ClassVar[bool] = False   # has a linear form (defines linear_part): fitted on the fast path
    signature: ClassVar[str] = ""      # what the effect looks like, in a vibration engineer's words
    fit_grid: ClassVar[dict[str, tuple]] = {}            # starting values of the fit, per parameter
    complex_pairs: ClassVar[tuple[tuple[str, str], ...]] = ()  # (a, psi): output linear in a e^{j psi}
    #: groups of parameters a diagnosis may leave at their defaults one group at a time (a
    #: runout's shaft orders, an anisotropy's bearings), when the records do not need them
    parameter_groups: ClassVar[tuple[tuple[str, ...], ...]] = ()
    #: a parameter's name in a report's sentence (a complex pair's by its first member);
    #: unnamed ones read their Param's doc
    quantities: ClassVar[dict[str, str]] = {}
    #: True: the force rows at the planes "bearing1" and "bearing2" are along that bearing's
    #: actuator axes (F_x along the actuator's x, F_y along its y; geometry.actuator_angle_deg),
    #: as the control forces are (the AMB's); the kernel turns them into the machine's frame.
    #: False: every row is in the machine's frame.
    actuator_frame: ClassVar[bool] = False
    #: Where the effect that sets the radial bearings' axes (the AMB) keeps them in its
    #: ``law_params``: from this index on, 1.0 if any is turned (else 0.0), then cos and sin
    #: of the sensor angles of bearings 1 and 2 and of their actuator angles (``axes_params``).
    #: The kernel reads the probes along the sensor axes and turns ``actuator_frame`` rows
    #: with them. None: the effect sets no axes.
    axes_at: ClassVar[int | None] = None
    #: the kinds of record that show the effect: "vibration" (a running record: the diagnosis
    #: tries it), "frequency_response" (an injection record: ``twin identify --fit`` tries it).
    #: A loop's lags change a running record's 1X only as a balance change would (one
    #: frequency a speed), so they are sought in injection records
    seen_in: ClassVar[tuple[str, ...]] = ("vibration", "frequency_response")
    #: where a reading law acts (READING_STAGES, in the order they run): "probe", on what the
    #: probe sees (a runout: the record holds it); "electronics", filtering the probe's signal
    #: (the probe electronics: the record holds its output; the kernel then integrates the
    #: AMB's derivative filters by RK4); "controller", at the controller's input after the
    #: probe (a test signal: the record does not hold it)
    reading_stage: ClassVar[str] = "probe"
    #: the force rows are k_i times a change of the coils' current (an amplifier, a delay):
    #: the currents of a record (twin.sim.currents) add them
    adds_current: ClassVar[bool] = False
    #: its states follow an input through a stable filter (the loop's lags): a run starts
    #: them at rest with their input (their rates zero), wherever the other states start
    follower_states: ClassVar[bool] = False

    def __init__(self, machine, values: dict[str, float] | None = None, others: dict | None = None):
        self.machine = machine
        self.p = {k: v.default for k, v in self.params.items()}
        self.p.update(values or {})
        self.others = others or {}

    @classmethod
    def quantity(cls, key: str) -> str:
        """What parameter ``key`` is, in words a report can list."""
        return cls.quantities.get(key) or cls.params[key].doc.split(" (")[0]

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

    # linear part (twin.effects.linear_terms; summed by twin.linear) -------------------
    def linear_part(self) -> list[Term]:
        """What this effect adds to the linear model and the harmonic steady state.

        A class that defines it has a linear form (``harmonic``), even when the list is
        empty (touchdown: no contact in a steady run); one that does not is fitted by
        MuJoCo runs only."""
        return []

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "harmonic" in cls.__dict__:
            raise TypeError(f"{cls.__name__}: harmonic is derived; define linear_part() to give a linear form")
        cls.harmonic = cls.linear_part is not Effect.linear_part

    def __repr__(self):
        return f"{type(self).__name__}({self.p})"


READING_STAGES = ("probe", "electronics", "controller")


def axes_params(machine) -> list[float]:
    """The radial bearings' axes as the kernel takes them (``Effect.axes_at``): 1.0 if any
    angle is not 0 (else 0.0), then (cos, sin) of the sensor angle of bearing 1 and 2 and of
    their actuator angle (geometry.sensor_angle_deg, actuator_angle_deg)."""
    angles = [*machine.sensor_angles_deg, *machine.actuator_angles_deg]
    out = [1.0 if any(a != 0.0 for a in angles) else 0.0]
    for a in angles:
        r = math.radians(a)
        out += [math.cos(r), math.sin(r)]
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
                asked = [e for e in wanted if e not in ALWAYS_ON and REGISTRY[e].kind != "contact"]
                raise UsageError(f"effect {n!r} needs {r!r}; add it: --effects {','.join([*asked, r])}")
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
