"""The time-domain engine: the spindle in MuJoCo, with the effects' forces applied.

Every RK4 stage calls the control callback. It reads the stage's state (qpos, qvel,
activations), runs each effect's law, and writes the body wrench (``xfrc_applied``)
and the state rates (``ctrl`` of the integrator actuators, so act' = ctrl is integrated
inside the stages too). The laws are composed and compiled into one native callback
(twin.sim.kernel), which also records each sample at the start of its step, so Python runs
only between chunks of steps: for the divergence and touchdown checks and streaming.

Kinematics come from qpos directly (not ``site_xpos``, which after ``mj_step`` still
describes the start of the step).
"""
from __future__ import annotations

import math
import sys
import threading
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from twin.sim import mjcf
from twin.sim.kernel import REC_FIXED, STAGES_PER_STEP, Kernel
from twin.sim.events import TouchdownEvent
from twin.sim.injection import injection_laws
from twin.effects import ALWAYS_ON, build_effects
from twin.effects.base import N_COMMON, READING_STAGES
from twin.core.catalogue import TOUCHDOWN
from twin.core.errors import MachineError, UsageError
from twin.core.profile import SpeedProfile
from twin.core.progress import StageProgress, quiet
from twin.core.result import DISPLACEMENTS, Result, keyphasor_from_angle
from twin.core.settings import DEFAULT_CONTROLLER_HZ, DEFAULT_DT  # noqa: F401  (DEFAULT_CONTROLLER_HZ: the engine's to its callers)

SPIN_BANDWIDTH = 200.0   # rad/s, of the reference angle follower (drive="follow")
SPEED_BANDWIDTH = 10.0   # rad/s, of the speed-controlled drive (drive="speed")
CHECK_EVERY_S = 0.01     # s of rotor time between Python's checks of a run
CONTACT_CHECK_EVERY_S = 0.002   # s, in a touchdown study (contact detection goes on near the rings)
_RUN_LOCK = threading.RLock()   # MuJoCo's control callback is global: one run at a time per process


class SimulationError(RuntimeError):
    """A run that had to stop; ``result`` keeps what was computed up to then."""

    def __init__(self, message: str, result: Result | None = None):
        super().__init__(message)
        self.result = result


@dataclass
class Options:
    dt: float = DEFAULT_DT           # s, RK4 step at most; reduced for stability, adjusted to divide 1/fs
    fs: float = 5000.0               # Hz, sampling rate of the record
    controller: str | None = None    # "continuous" or "digital"; None: the machine's (controller_options)
    controller_hz: float | None = None   # Hz, the digital controller's rate (>= 10 kHz); None: the machine's
    gravity: bool = True
    record_forces: bool = True
    progress: object = None          # None: a bar when stderr is a terminal; False: none; or a
                                     # twin.core.progress.Progress, called ("simulating", fraction)
    drive: str = "follow"            # "follow": the rotor angle follows the profile;
                                     # "speed": a speed-controlled drive applies torque
    drive_torque_max: float = 0.5    # N m, torque limit of the speed-controlled drive
    compiled: bool = True            # False: the laws run as Python (slow; to debug a law)
    injection: object = None         # a twin.sim.injection.InjectionPlan: test signals into the loop


STEPS_PER_SIGNAL_PERIOD = 16     # RK4 steps a period of a test signal's fastest line, at least
KEYPHASOR_LOOKBACK = 65536      # samples before a block whose revolutions count as reached (keyphasor_from_angle)
RK4_STABLE = 2.5                 # |lambda| dt of the fastest pole RK4 integrates: stable (its real-axis limit is 2.79)
RK4_ACCURATE = 0.3               # ... and followed to (0.3)^4 / 120 = 7e-5 of a test signal's response near it


def controller_options(machine, options: Options) -> Options:
    """``options`` with the controller the machine file gives where they leave it open (None):
    digital at controller.sample_rate_hz when the machine sets it, else the continuous law
    (and DEFAULT_CONTROLLER_HZ for a digital run the options ask for without a rate)."""
    rate = machine.controller_hz
    controller = options.controller if options.controller is not None else ("digital" if rate > 0 else "continuous")
    hz = options.controller_hz if options.controller_hz is not None else (rate if rate > 0 else DEFAULT_CONTROLLER_HZ)
    return replace(options, controller=controller, controller_hz=float(hz))


class Simulation:
    """The spindle with a set of effects, following a speed profile.

    ``effects``: catalogue names beyond the always-on ``amb`` and ``unbalance``.
    ``touchdown`` in the list means the run studies touchdown and carries on through
    contact; without it a run stops at the first contact.
    """

    def __init__(self, machine, effects=(), options: Options | None = None, always_on=ALWAYS_ON):
        self.machine = machine
        self.opt = controller_options(machine, options or Options())
        rate_from_machine = (options or Options()).controller_hz is None and machine.controller_hz > 0
        if self.opt.controller not in ("continuous", "digital"):
            raise UsageError(f"controller must be 'continuous' or 'digital', not {self.opt.controller!r}")
        if self.opt.controller == "digital" and self.opt.controller_hz < 10000:
            raise UsageError(f"a digital controller must run at 10 kHz or faster, not {self.opt.controller_hz:g} Hz")
        names = list(dict.fromkeys([*always_on, *effects]))
        self.studies_touchdown = TOUCHDOWN in names
        if TOUCHDOWN not in names:
            names.append(TOUCHDOWN)   # geometry is always there; see studies_touchdown
        self.effects = build_effects(machine, names, always_on=())
        self.injections = injection_laws(machine, self.opt.injection, self.effects.get("amb"))
        self.effects.update(self.injections)
        self.state_layout = []          # (effect name, number of states)
        state_names = []
        for n, e in self.effects.items():
            if e.state_names:
                self.state_layout.append((n, len(e.state_names)))
                state_names += [f"{n}.{s}" for s in e.state_names]
        state_names.append("rotor.angle")
        self.xml = mjcf.generate(machine, state_names, backup_rings=self.studies_touchdown)
        m = self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(m)
        self._lookup(state_names)
        dt_max = min(self.opt.dt, self.stable_step(), self.signal_step())
        if self.opt.controller == "digital":
            n_ctrl = max(1, math.ceil((1.0 / self.opt.controller_hz) / dt_max * (1 - 1e-9)))
            dt = 1.0 / (self.opt.controller_hz * n_ctrl)
            n_sample = round((1.0 / self.opt.fs) / dt)
            if n_sample < 1 or abs(n_sample * dt * self.opt.fs - 1) > 1e-9:
                rate = (f"{machine.source}: controller.sample_rate_hz = {self.opt.controller_hz:g}"
                        if rate_from_machine else f"the digital controller rate {self.opt.controller_hz:g} Hz")
                raise (MachineError if rate_from_machine else UsageError)(
                    f"{rate} must be a whole multiple of the sampling rate {self.opt.fs:g} Hz "
                    f"(the run samples the rotor at the controller's ticks)")
            self.steps_per_tick = n_ctrl
        else:
            n_sample = max(1, math.ceil((1.0 / self.opt.fs) / dt_max * (1 - 1e-9)))
            dt = 1.0 / (self.opt.fs * n_sample)
        self.steps_per_sample = n_sample
        m.opt.timestep = dt
        if not self.opt.gravity:
            m.opt.gravity[:] = 0.0
        self.force_effects = [e for e in self.effects.values() if e.kind == "force"]
        # in the order of their stages: what the probes see, their electronics, the controller's input
        self.reading_effects = sorted((e for e in self.effects.values() if e.kind == "reading"),
                                      key=lambda e: READING_STAGES.index(e.reading_stage))
        self.digital = self.opt.controller == "digital"
        if self.opt.drive not in ("follow", "speed"):
            raise UsageError(f"drive must be 'follow' or 'speed', not {self.opt.drive!r}")
        self._drive_bw = SPIN_BANDWIDTH if self.opt.drive == "follow" else SPEED_BANDWIDTH
        self._tau_max = None if self.opt.drive == "follow" else self.opt.drive_torque_max
        self._J_p = machine["rotor"]["J_polar"]   # kg m^2, for the drive torque
        self._kernel = None
        friction = self.effects[TOUCHDOWN].p["friction"]
        for geom in range(m.ngeom):   # MuJoCo takes the larger friction of a pair: set both sides
            if m.geom_contype[geom] or m.geom_conaffinity[geom]:
                m.geom_friction[geom, 0] = friction

    @property
    def model_effects(self) -> dict:
        """The effects the linear model has: all but the backup bearings' contact and the test signals."""
        return {k: v for k, v in self.effects.items() if k != TOUCHDOWN and k not in self.injections}

    def stable_step(self) -> float:
        """Largest RK4 step, s, that keeps |lambda| dt <= RK4_STABLE for the fastest pole of
        the linear model that RK4 integrates. The AMB's derivative filters (tau_d = 50 us,
        the four fastest poles by far) do not count when the kernel integrates them exactly
        (a continuous controller); the digital one holds them between ticks. A run with test
        signals whose filters RK4 integrates takes RK4_ACCURATE for them: their response
        reaches up to the filters' pole, where a step stable enough for a running record
        leaves 5e-4 of error in the coils' current at 2 kHz."""
        from twin.linear.model import LinearModel

        lin = self.model_effects
        if "amb" not in lin:
            return math.inf
        model = LinearModel(self.machine, lin, 0.0)
        lam = np.sort(np.abs(model.eigenvalues()))
        by_rk4 = not self.exact_filters and self.opt.controller != "digital"   # the derivative filters' poles
        fastest = lam[-1] if by_rk4 else lam[-5]
        lags = [lag.fastest_rate for lag in model.lags]   # the loop's lags' own states (amplifier, delay, probe)
        step = RK4_STABLE / max([fastest, *lags])
        return min(step, RK4_ACCURATE / lam[-1]) if by_rk4 and self.injections else step

    def signal_step(self) -> float:
        """Largest RK4 step, s, that follows the fastest line of the run's test signals with
        STEPS_PER_SIGNAL_PERIOD steps a period (RK4's error there ~ (nu dt)^4 / 120, 2e-4)."""
        top = max((f for law in self.injections.values() for i in law.injections for f in i.lines_hz), default=0.0)
        return 1.0 / (STEPS_PER_SIGNAL_PERIOD * top) if top > 0 else math.inf

    @property
    def exact_filters(self) -> bool:
        """Whether the kernel integrates the AMB's derivative filters exactly: a continuous
        controller, and no effect whose states follow the loop's signals (``follower_states``:
        a probe filter, whose state's rate is not in the readings' rate the exact filters
        take; an amplifier's lag or a delay, whose states integrate the command at RK4's
        inner stages, where the exact filters' output is an extrapolation: at 2 kHz the coil
        current came out 3% off the linear model). RK4 then integrates the filters, at a
        step their poles allow."""
        return self.opt.controller != "digital" and not any(e.follower_states for e in self.effects.values())

    # set-up ------------------------------------------------------------------------
    def _lookup(self, state_names):
        m = self.model
        self.body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "rotor")
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rotor")
        self.qadr, self.vadr = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
        self.act_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"state_{n}") for n in state_names]
        if -1 in self.act_ids or self.act_ids != list(range(self.act_ids[0], self.act_ids[0] + len(self.act_ids))):
            raise RuntimeError("state actuators are missing or out of order in the MJCF")
        self.act0 = m.actuator_actadr[self.act_ids[0]]
        self.ctrl0 = self.act_ids[0]
        self.n_states = len(state_names)
        site = lambda n: m.site_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)]
        self.z_sensor = (float(site("sensor1")[2]), float(site("sensor2")[2]))
        self.z_backup = (float(site("bearing1")[2]), float(site("bearing2")[2]))
        self.journal_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"journal{j}") for j in (1, 2)]
        self.clearance = self.machine["geometry"]["backup_clearance"]

    # the compiled laws ---------------------------------------------------------------
    @property
    def kernel(self) -> Kernel:
        """The composed laws of this run's effects (built at first use)."""
        if self._kernel is None:
            at, n_x = self._state_offsets()
            kern = Kernel(self._laws(at), n_x, compiled=self.opt.compiled)
            kern.set_layout(self.qadr, self.vadr, self.act0, self.ctrl0, self.body, self.n_states,
                            self.steps_per_sample)
            kern.set_stations(self.z_sensor, self.z_backup, self.clearance)
            kern.set_drive(self._J_p, self._drive_bw, math.inf if self._tau_max is None else self._tau_max)
            amb = self.effects.get("amb")
            if amb is not None and self.digital:
                kern.set_digital(at["amb"], self.steps_per_tick, self.steps_per_tick * self.model.opt.timestep,
                                 amb.K_t, amb.tau_d)
            elif amb is not None and self.exact_filters:
                kern.set_filters(at["amb"], amb.K_t, amb.tau_d)
            self._kernel = kern
        return self._kernel

    def _state_offsets(self):
        """({effect: offset of its first state in x}, length of x)."""
        at, off = {}, N_COMMON
        for n, cnt in self.state_layout:
            at[n] = off
            off += cnt
        return at, off

    def _laws(self, at):
        """(name, law, phase, params, force rows) per effect: reading laws first (phase 0)."""
        laws = []
        for phase, group in ((0, self.reading_effects), (1, self.force_effects)):
            for e in group:
                if e.law is None:
                    raise TypeError(f"effect {e.name!r} has no law: set law = staticmethod(function), "
                                    f"see twin.effects.base.Effect.law")
                laws.append((e.name, e.law, phase, e.law_params(at), len(e.planes) if phase else 0))
        return laws

    def initial_state(self, profile: SpeedProfile, steady: bool = True):
        """Levitated equilibrium under gravity, plus (``steady``) the harmonic steady state
        at the start speed: (qpos 7, qvel 6, act) at the profile's first instant."""
        from twin.linear.harmonic import SteadyState

        t0 = profile.t_start
        th0, w0, _, _, f0 = profile.at(t0)
        qpos = np.array([0, 0, 0, math.cos(th0 / 2), 0, 0, math.sin(th0 / 2)], float)
        qvel = np.array([0, 0, 0, 0, 0, w0], float)
        act = np.zeros(self.n_states)
        act[-1] = th0
        linear_effects = self.model_effects
        self.start_note = "levitated"
        if w0 > 0 and steady:
            steady_state = SteadyState(self.machine, linear_effects, w0, f0, theta0=th0 - w0 * t0)
            orbit = steady_state.states(t0 + np.linspace(0, 2 * np.pi / w0, 64))
            reach = max(np.max(np.hypot(orbit[0] + z * orbit[2], orbit[1] + z * orbit[3])) for z in self.z_backup)
            if reach > 0.8 * self.clearance:
                self.start_note = (f"levitated: the steady orbit ({reach * 1e6:.0f} um) would reach "
                                   f"the backup clearance")
                steady = False
        if w0 > 0 and steady:
            self.start_note = "steady state"
            linear = steady_state.states([t0])[:, 0]   # the linear model's 16 states at t0
            x, y, px, py = linear[0:4]
            vx, vy, vpx, vpy = linear[4:8]
            # slopes p_x = r02, p_y = r12: small rotation about y by p_x and about x by -p_y
            qrot = np.zeros(4)
            mujoco.mju_euler2Quat(qrot, np.array([-py, px, 0.0]), "XYZ")
            qspin = np.array([math.cos(th0 / 2), 0, 0, math.sin(th0 / 2)])
            qfull = np.zeros(4)
            mujoco.mju_mulQuat(qfull, qrot, qspin)
            qpos[:2], qpos[3:7] = (x, y), qfull
            # world angular velocity (-vpy, vpx, w0) -> body frame
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, qfull)
            R = R.reshape(3, 3)
            w_world = np.array([-vpy, vpx, 0.0]) + w0 * R[:, 2]
            qvel[:2], qvel[3:6] = (vx, vy), R.T @ w_world
            amb_states = np.column_stack([linear[8:12], linear[12:16]]).ravel()  # int, filt per radial axis
            act[0:8] = amb_states
        act[:self.n_states - 1] += self._preload(profile)
        return qpos, qvel, self._followers_settled(qpos, qvel, act, t0)

    def _followers(self) -> list[int]:
        """Indices of the states of effects whose states follow an input (``follower_states``)."""
        return [i for i in range(self.n_states - 1)
                if self.effects[self._state_name(i).split(".")[0]].follower_states]

    def _followers_settled(self, qpos, qvel, act, t: float) -> np.ndarray:
        """``act`` with the follower states (the loop's lags) set so that their rates are zero at
        this state (they are linear in them: one least-squares step on their Jacobian)."""
        followers = self._followers()
        if not followers:
            return act
        m, d, kern = self.model, self.data, self.kernel
        d.time = t
        d.qpos[self.qadr:self.qadr + 7], d.qvel[self.vadr:self.vadr + 6] = qpos, qvel

        def rates(states):
            d.act[self.act0:self.act0 + self.n_states] = states
            kern.evaluate(m, d)
            return d.ctrl[[self.ctrl0 + i for i in followers]].copy()

        r0 = rates(act)
        J = np.empty((len(followers), len(followers)))
        for k, i in enumerate(followers):
            moved = act.copy()
            moved[i] += 1.0
            J[:, k] = rates(moved) - r0
        out = act.copy()
        out[followers] -= np.linalg.lstsq(J, r0, rcond=None)[0]
        return out

    def _preload(self, profile) -> np.ndarray:
        """Controller states that carry gravity at the centred rotor (integrators preloaded)."""
        m = self.model
        weight = np.array(m.opt.gravity) * self.machine["rotor"]["mass"]   # N
        kern = self.kernel
        at_rest = SpeedProfile(np.array([0.0, 1.0]), [0.0, 0.0], [profile.at(profile.t_start)[4]] * 2)
        kern.load_profile(at_rest)
        n_ctrl = self.n_states - 1
        integrators = [i for i in range(n_ctrl) if self._state_name(i) in self._preloadable]
        d = self.data

        def wrench(states):
            with kern.without_reading_laws():   # gravity only: no runout or other reading law at the rest angle
                centred = np.array([0, 0, 0, 1.0, 0, 0, 0])
                states = self._followers_settled(centred, np.zeros(6), np.append(states, 0.0), 0.0)
                d.time = 0.0
                d.qpos[:], d.qvel[:], d.act[:] = 0.0, 0.0, 0.0
                d.qpos[self.qadr + 3] = 1.0
                d.act[self.act0:self.act0 + self.n_states] = states
                kern.evaluate(m, d)
            return d.xfrc_applied[self.body, :5].copy()

        base = np.zeros(n_ctrl)
        wrench0 = wrench(base)
        J = np.empty((5, len(integrators)))   # the wrench's Jacobian in the integrators
        for k, i in enumerate(integrators):
            a = base.copy()
            a[i] = 1.0
            J[:, k] = wrench(a) - wrench0
        signals = sum((law.wrench_at(0.0) for law in self.injections.values()), np.zeros(5))
        target = -np.array([weight[0], weight[1], weight[2], 0.0, 0.0]) - (wrench0 - signals)   # the weight only
        base[integrators] = np.linalg.lstsq(J, target, rcond=None)[0]
        return base

    @property
    def _preloadable(self):
        return {f"{n}.{s}" for n, e in self.effects.items() for s in e.preload_states}

    def _state_name(self, i):
        k = 0
        for n, cnt in self.state_layout:
            if i < k + cnt:
                return f"{n}.{self.effects[n].state_names[i - k]}"
            k += cnt
        return "rotor.angle"

    def run(self, profile: SpeedProfile, t_record: float = 0.0, start: str = "steady",
            on_block=None, block_s: float = 0.25, keep: bool = True) -> Result:
        """Integrate from the profile's start to its end; record from t_record on.

        ``start``: "steady" begins in the harmonic steady state of the start speed (a
        machine that has been running), "levitated" at the centred rotor.
        ``on_block(result, i0, i1)`` is called with each new block of samples i0 to i1
        (every ``block_s`` s of record, and the last, also when the run stops early):
        ``result`` is the record so far, or with ``keep=False`` the block's own samples.
        ``keep=False`` streams: the run holds only a few blocks, whatever its length, and
        the Result it returns has no samples (its meta and events)."""
        if start not in ("steady", "levitated"):
            raise UsageError(f"start must be 'steady' or 'levitated', not {start!r}")
        self._start(profile, steady=start == "steady")
        dt = self.model.opt.timestep
        n_total = int(round((profile.t_end - profile.t_start) / dt))
        n_skip = int(round((t_record - profile.t_start) / dt))
        n_samples = max(0, (n_total - n_skip) // self.steps_per_sample)
        block = max(1, int(round(block_s * self.opt.fs)))
        chunk = math.ceil(self._check_every() / self.steps_per_sample) + 1   # samples between Python's looks
        recorder = _Recorder(self, n_samples, t_record, ring=0 if keep else 2 * (block + chunk) + 1)
        kern = self.kernel
        kern.load_profile(profile)
        kern.start_run(recorder.buffer, n_skip, n_samples, recorder.n_force_rows, dt)
        blocks = _Blocks(on_block, block, n_samples, whole=keep)
        with _RUN_LOCK:   # the control callback is global: one run at a time in a process
            try:
                with kern.running(self.model, self.data):
                    self._integrate(n_total, recorder, blocks)
            except SimulationError as e:
                blocks.send(recorder, last=True)
                e.result = recorder.result() if keep else recorder.result(recorder.filled, recorder.filled)
                raise
        self._check_stable(self.data)
        return recorder.result() if keep else recorder.result(recorder.filled, recorder.filled)

    def _start(self, profile: SpeedProfile, steady: bool):
        """MuJoCo's data reset to the initial state at the profile's first instant."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        qpos, qvel, act = self.initial_state(profile, steady=steady)
        d.time = self._t_start = profile.t_start
        d.qpos[self.qadr:self.qadr + 7] = qpos
        d.qvel[self.vadr:self.vadr + 6] = qvel
        d.act[self.act0:self.act0 + self.n_states] = act

    def _integrate(self, n_total: int, recorder: _Recorder, blocks: _Blocks):
        """n_total steps in chunks; between chunks Python checks the run, watches the backup
        bearings, streams the new samples and shows progress."""
        m, d, kern = self.model, self.data, self.kernel
        bar, own_bar = _progress_of(self.opt.progress)
        bar("simulating", 0.0)
        chunk = self._check_every()
        report = max(chunk, round(0.2 / m.opt.timestep))   # steps between updates of the progress bar
        centre = d.qpos[self.qadr:self.qadr + 3]
        lim = 10 * self.machine["amb"]["gap"]
        contact_on = False
        step = 0
        try:
            while step < n_total:
                n_steps = min(chunk, n_total - step)
                mujoco.mj_step(m, d, n_steps)
                step += n_steps
                recorder.filled = kern.samples_recorded
                # MuJoCo resets the data on an instability, which stops the kernel's count: look every chunk
                if kern.calls != STAGES_PER_STEP * step or not max(map(abs, centre.tolist())) < lim:
                    self._check_stable(d, in_run=True)
                    self._check_calls(step)
                contact_on = self._watch_touchdown(recorder, contact_on)
                blocks.send(recorder)
                if step % report < n_steps:
                    bar("simulating", step / max(n_total, 1))
        finally:
            if own_bar:
                bar.close()

    def _check_every(self) -> int:
        """Steps between Python's checks of a run."""
        every = CONTACT_CHECK_EVERY_S if self.studies_touchdown else CHECK_EVERY_S
        return max(1, round(every / self.model.opt.timestep))

    def _check_calls(self, step: int):
        calls = self.kernel.calls
        if calls != STAGES_PER_STEP * step:
            raise RuntimeError(f"the control callback ran {calls} times in {step} steps; "
                               f"the kernel expects {STAGES_PER_STEP} per step (RK4)")

    def _watch_touchdown(self, recorder, contact_on):
        """Touchdown events from the kernel's watch; contact on while the rotor is near the rings."""
        kern = self.kernel
        for j in range(2):
            reached = kern.touchdown_at(j)
            if reached is not None and not recorder.touched[j]:
                recorder.touched[j] = True
                t, X, Y = reached
                event = TouchdownEvent(t, j + 1, X, Y)
                recorder.events.append(event)
                if not self.studies_touchdown:
                    self._stop_at_touchdown(recorder, event)
        worst = kern.take_worst_radius()
        want = self.studies_touchdown and worst > 0.5 * self.clearance
        if want != contact_on:
            self._set_contact(want)
        return want

    def _stop_at_touchdown(self, recorder, event: TouchdownEvent):
        """A run that does not study touchdown ends at the first contact, its record cut there."""
        t = event.time_s
        recorder.filled = min(recorder.filled, recorder.samples_until(t))
        recorded = "" if t >= 0 else "; nothing was recorded"
        raise SimulationError(
            f"touchdown {event.when} on backup bearing {event.bearing} at {event.angle_deg:.0f} deg (radius "
            f"{event.radius_m * 1e6:.0f} um, clearance {self.clearance * 1e6:.0f} um){recorded}; add the effect "
            f"'touchdown' to study it")

    def _set_contact(self, on: bool):
        m = self.model
        if on:
            m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        else:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)

    _WARNINGS = tuple((w, int(getattr(mujoco.mjtWarning, w))) for w in
                      ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL"))

    def _check_stable(self, d, in_run: bool = False):
        """Stop a run that diverged: MuJoCo's warnings, or the rotor out of the bearing gap."""
        bad = [w for w, i in self._WARNINGS if d.warning[i].number > 0]
        q = d.qpos[self.qadr:self.qadr + 3]
        lim = 10 * self.machine["amb"]["gap"]
        if bad or not (abs(q[0]) < lim and abs(q[1]) < lim and abs(q[2]) < lim):
            t = d.time
            if bad and in_run:
                # MuJoCo reset the data (and its time): the last step the kernel saw whole
                t = self._t_start + (self._kernel.calls // STAGES_PER_STEP) * self.model.opt.timestep
            raise SimulationError(
                f"the simulation diverged at t = {t:.4f} s "
                f"({', '.join(bad) or 'rotor left the bearing gap'}); the record up to then is kept")


class _Recorder:
    """The record's channels: one buffer the kernel fills at each sample instant, the whole
    record (kept) or a ring of ``ring`` samples that the blocks are taken from (streamed)."""

    def __init__(self, sim: Simulation, n: int, t_record: float, ring: int = 0):
        self.sim, self.n_samples, self.filled = sim, n, 0   # samples wanted, and filled so far
        self.t_record, self.fs = t_record, sim.opt.fs
        self.force_columns = {}
        rows = 0
        if sim.opt.record_forces:
            for e in sim.force_effects:
                for p in e.planes:
                    for a in ("x", "y") if p != "axial" else ("z",):
                        self.force_columns[f"force.{e.name}.{p}.{a}"] = len(REC_FIXED) + 3 * rows + "xyz".index(a)
                    rows += 1
        self.n_force_rows = rows
        self.kept = not ring or ring >= n
        self.buffer = np.zeros((len(REC_FIXED) + 3 * rows, n if self.kept else ring))   # the kernel writes
        self.events: list[TouchdownEvent] = []                                        # sample i at i % width
        self.touched = [False, False]
        self._reached: dict[int, float] = {}   # sample i -> the largest rotor angle of the blocks given before it

    def samples_until(self, t: float) -> int:
        """How many samples the record has at times <= t."""
        return int(np.clip(math.floor((t - self.t_record) * self.fs * (1 + 1e-12)) + 1, 0, self.n_samples))

    def _angles_before(self, i0: int) -> np.ndarray | None:
        """The rotor angles a block from sample i0 counts as reached (keyphasor_from_angle): the
        largest of the blocks already given (a stream's in order), else the samples still held."""
        if i0 == 0:
            return None
        if i0 in self._reached:
            return np.array([self._reached[i0]])
        first = max(0, i0 - KEYPHASOR_LOOKBACK) if self.kept else max(0, self.filled - self.buffer.shape[1])
        return self.buffer[REC_FIXED.index("theta"), np.arange(first, i0) % self.buffer.shape[1]]

    def result(self, i0: int = 0, i1: int | None = None) -> Result:
        """Samples i0 to i1 (default: all so far); streamed, only those still in the ring."""
        i1 = self.filled if i1 is None else i1
        cols = np.arange(i0, i1) % self.buffer.shape[1] if not self.kept else slice(i0, i1)
        channels = {k: self.buffer[r, cols] for r, k in enumerate(REC_FIXED)}
        channels.update({k: self.buffer[r, cols] for k, r in self.force_columns.items()})
        theta = channels["theta"]
        channels["keyphasor"] = keyphasor_from_angle(theta, self._angles_before(i0))
        if len(theta):
            self._reached[i1] = max(self._reached.get(i0, -math.inf), float(np.max(theta)))
        sim = self.sim
        t = self.t_record + np.arange(i0, i1) / self.fs
        for law in sim.injections.values():     # the test signals, and the probes without them
            channels.update(law.columns(t))
            offsets = law.reading_offsets(t)
            if offsets is not None:
                for r, name in enumerate(DISPLACEMENTS):
                    channels[name] = channels[name] - offsets[r]
        meta = {"machine": sim.machine.source,
                "effects": {k: dict(v.p) for k, v in sim.effects.items()
                            if k != TOUCHDOWN or sim.studies_touchdown},
                "fs": sim.opt.fs, "dt": sim.model.opt.timestep, "controller": sim.opt.controller,
                "start": sim.start_note, "compiled": sim.kernel.compiled,
                "interpreted_because": sim.kernel.why_interpreted,
                "complete": self.filled == self.n_samples, "samples": self.n_samples}   # samples: the run's whole record
        if sim.injections:
            meta["injection"] = sim.opt.injection.to_dict()
        meta["adds_current"] = [n for n, e in sim.effects.items() if e.adds_current]
        return Result(t, channels, meta, list(self.events))


class _Blocks:
    """Hands each new block of samples (every ``size`` samples, and the last) to
    ``on_block(result, i0, i1)``: the record so far when it is kept, the block's own samples
    when it is streamed."""

    def __init__(self, on_block, size: int, n_samples: int, whole: bool = True):
        self.on_block, self.size, self.n_samples, self.sent, self.whole = on_block, size, n_samples, 0, whole

    def send(self, recorder: _Recorder, last: bool = False):
        i = recorder.filled
        due = i - self.sent >= self.size or ((last or i == self.n_samples) and self.sent < i)
        if self.on_block is not None and due:   # streamed: the block's own samples, even when the ring holds all
            self.on_block(recorder.result() if self.whole else recorder.result(self.sent, i), self.sent, i)
            self.sent = i


def _progress_of(option) -> tuple:
    """(the run's progress callable, whether the run made it and so closes it) of Options.progress."""
    if callable(option):
        return option, False
    if option is False or (option is None and not sys.stderr.isatty()):
        return quiet, False
    return StageProgress(tty=True), True


def simulate(machine, effects=(), rpm=2000.0, duration=1.0, rpm_end=None, settle=3.0,
             options: Options | None = None, on_block=None, keep: bool = True, block_s: float = 0.25) -> Result:
    """Run the spindle at constant ``rpm`` (or a ramp to ``rpm_end``) and record ``duration`` s
    after ``settle`` s of settling. Record time starts at 0 with the rotor angle at 0.
    ``on_block``, ``keep``, ``block_s``: see Simulation.run (keep=False streams the record to
    on_block)."""
    sim = Simulation(machine, effects, options)
    if rpm_end is None or rpm_end == rpm:
        prof = SpeedProfile.constant(machine, rpm, duration, settle)
    else:
        prof = SpeedProfile.ramp(machine, rpm, rpm_end, duration, settle)
    res = sim.run(prof, t_record=0.0, on_block=on_block, keep=keep, block_s=block_s)
    res.meta.update({"rpm": rpm, "rpm_end": rpm_end, "duration": duration, "settle": settle})
    return res
