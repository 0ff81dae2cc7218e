"""The time-domain engine: the spindle in MuJoCo, with the effects' forces applied.

Every RK4 stage calls the control callback, which reads the stage's state (qpos, qvel,
activations), asks each effect for its forces, readings and state derivatives, and
writes the body wrench (``xfrc_applied``) and the state derivatives (``ctrl`` of the
integrator actuators, so act' = ctrl is integrated inside the stages too). Nothing in
the callback advances state itself, so four calls per step do no harm.

Kinematics come from qpos directly (not ``site_xpos``, which after ``mj_step`` still
describes the start of the step).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from twin import mjcf
from twin.effects import ALWAYS_ON, State, build_effects
from twin.profile import SpeedProfile
from twin.result import Result, keyphasor_from_angle

SPIN_BANDWIDTH = 200.0   # rad/s, of the reference angle follower (drive="follow")
SPEED_BANDWIDTH = 10.0   # rad/s, of the speed-controlled drive (drive="speed")


class SimulationError(RuntimeError):
    """A run that had to stop; ``result`` keeps what was computed up to then."""

    def __init__(self, message: str, result: Result | None = None):
        super().__init__(message)
        self.result = result


@dataclass
class Options:
    dt: float = 1e-4                 # s, RK4 step at most; reduced for stability, adjusted to divide 1/fs
    fs: float = 5000.0               # Hz, sampling rate of the record
    controller: str = "continuous"   # or "digital"
    controller_hz: float = 20000.0   # Hz, sampling rate of the digital controller (>= 10 kHz)
    gravity: bool = True
    record_forces: bool = True
    progress: bool | None = None     # None: a bar when stderr is a terminal
    drive: str = "follow"            # "follow": the rotor angle follows the profile;
                                     # "speed": a speed-controlled drive applies torque
    drive_torque_max: float = 0.5    # N m, torque limit of the speed-controlled drive


class Simulation:
    """The spindle with a set of effects, following a speed profile.

    ``effects``: catalogue names beyond the always-on ``amb`` and ``unbalance``.
    ``touchdown`` in the list means the run studies touchdown and carries on through
    contact; without it a run stops at the first contact.
    """

    def __init__(self, machine, effects=(), options: Options | None = None, always_on=ALWAYS_ON):
        self.machine = machine
        self.opt = options or Options()
        if self.opt.controller not in ("continuous", "digital"):
            raise ValueError(f"controller must be 'continuous' or 'digital', not {self.opt.controller!r}")
        if self.opt.controller == "digital" and self.opt.controller_hz < 10000:
            raise ValueError(f"a digital controller must run at 10 kHz or faster, not {self.opt.controller_hz:g} Hz")
        names = list(dict.fromkeys([*always_on, *effects]))
        self.studies_touchdown = "touchdown" in names
        if "touchdown" not in names:
            names.append("touchdown")   # geometry is always there; see studies_touchdown
        self.effects = build_effects(machine, names, always_on=())
        self.state_layout = []          # (effect name, number of states)
        names_states = []
        for n, e in self.effects.items():
            if e.state_names:
                self.state_layout.append((n, len(e.state_names)))
                names_states += [f"{n}.{s}" for s in e.state_names]
        names_states.append("rotor.angle")
        self.xml = mjcf.generate(machine, names_states)
        m = self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(m)
        self._lookup(names_states)
        dt_max = min(self.opt.dt, self.stable_step())
        if self.opt.controller == "digital":
            n_ctrl = max(1, math.ceil((1.0 / self.opt.controller_hz) / dt_max * (1 - 1e-9)))
            dt = 1.0 / (self.opt.controller_hz * n_ctrl)
            n_sample = round((1.0 / self.opt.fs) / dt)
            if n_sample < 1 or abs(n_sample * dt * self.opt.fs - 1) > 1e-9:
                raise ValueError(f"the digital controller rate {self.opt.controller_hz:g} Hz must be a whole "
                                 f"multiple of the sampling rate {self.opt.fs:g} Hz")
            self.steps_per_tick = n_ctrl
        else:
            n_sample = max(1, math.ceil((1.0 / self.opt.fs) / dt_max * (1 - 1e-9)))
            dt = 1.0 / (self.opt.fs * n_sample)
        self.steps_per_sample = n_sample
        m.opt.timestep = dt
        if not self.opt.gravity:
            m.opt.gravity[:] = 0.0
        self.force_effects = [e for e in self.effects.values() if e.kind == "force"]
        self.reading_effects = [e for e in self.effects.values() if e.kind == "reading"]
        self.digital = self.opt.controller == "digital"
        if self.opt.drive not in ("follow", "speed"):
            raise ValueError(f"drive must be 'follow' or 'speed', not {self.opt.drive!r}")
        self._drive_bw = SPIN_BANDWIDTH if self.opt.drive == "follow" else SPEED_BANDWIDTH
        self._tau_max = None if self.opt.drive == "follow" else self.opt.drive_torque_max
        self._J_p = machine["rotor"]["J_polar"]   # kg m^2, read in every RK4 stage
        fr = self.effects["touchdown"].p["friction"]
        for g in range(m.ngeom):   # MuJoCo takes the larger friction of a pair: set both sides
            if m.geom_contype[g] or m.geom_conaffinity[g]:
                m.geom_friction[g, 0] = fr

    def stable_step(self) -> float:
        """Largest RK4 step, s, that keeps |lambda| dt <= 2.5 for the fastest pole of the
        linear model (RK4's real-axis limit is 2.79); the AMB's derivative filter
        (tau_d = 50 us) sets it."""
        from twin.linear import LinearModel

        lin = {k: v for k, v in self.effects.items() if k != "touchdown"}
        if "amb" not in lin:
            return math.inf
        lam = np.abs(LinearModel(self.machine, lin, 0.0).eigenvalues()).max()
        return 2.5 / lam

    # set-up ------------------------------------------------------------------------
    def _lookup(self, names_states):
        m = self.model
        self.body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "rotor")
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rotor")
        self.qadr, self.vadr = m.jnt_qposadr[jid], m.jnt_dofadr[jid]
        self.act_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"state_{n}") for n in names_states]
        if -1 in self.act_ids or self.act_ids != list(range(self.act_ids[0], self.act_ids[0] + len(self.act_ids))):
            raise RuntimeError("state actuators are missing or out of order in the MJCF")
        self.act0 = m.actuator_actadr[self.act_ids[0]]
        self.ctrl0 = self.act_ids[0]
        self.n_states = len(names_states)
        site = lambda n: m.site_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)]
        self.z_sensor = (float(site("sensor1")[2]), float(site("sensor2")[2]))
        self.z_backup = (float(site("bearing1")[2]), float(site("bearing2")[2]))
        self.journal_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"journal{j}") for j in (1, 2)]
        self.clearance = self.machine["geometry"]["backup_clearance"]

    # the law of one instant ----------------------------------------------------------
    def _state(self, s: State, t: float, qpos, qvel, act, profile_at):
        q = self.qadr
        s.t = t
        s.x, s.y, s.z = qpos[q], qpos[q + 1], qpos[q + 2]
        w, a, b, c = qpos[q + 3], qpos[q + 4], qpos[q + 5], qpos[q + 6]
        s.r02, s.r12, r22 = 2 * (a * c + w * b), 2 * (b * c - w * a), 1 - 2 * (a * a + b * b)
        s.theta = act[self.n_states - 1]
        s.omega = qvel[self.vadr + 5]
        th_ref, w_ref, s.alpha, s.slip_angle, s.slip_hz = profile_at(t)
        k = 0
        for n, cnt in self.state_layout:
            s.states[n] = act[k:k + cnt]
            k += cnt
        x1, y1 = s.at(self.z_sensor[0])
        x2, y2 = s.at(self.z_sensor[1])
        rd = [x1, y1, x2, y2, s.z]
        for e in self.reading_effects:
            dr = e.reading(s)
            for i in range(4):
                rd[i] += dr[i]
        s.reading = rd
        return th_ref, w_ref, r22

    def _wrench(self, s: State, th_ref, w_ref, r22):
        """Net force and torque about the centre of gravity, world frame, N and N m."""
        ax, ay = s.r02, s.r12
        Fx = Fy = Fz = Tx = Ty = Tz = 0.0
        for e in self.force_effects:
            for zeta, fx, fy, fz in e.force(s):
                rx, ry, rz = zeta * ax, zeta * ay, zeta * r22
                Fx += fx
                Fy += fy
                Fz += fz
                Tx += ry * fz - rz * fy
                Ty += rz * fx - rx * fz
                Tz += rx * fy - ry * fx
        # the drive about the spin axis: a stiff angle follower, or a speed-controlled
        # drive (PI on speed, torque-limited), whose speed comes out of J_p omega' = tau
        bw = self._drive_bw
        tau = self._J_p * (s.alpha + 2 * bw * (w_ref - s.omega) + bw * bw * (th_ref - s.theta))
        if self._tau_max is not None:
            tau = max(-self._tau_max, min(self._tau_max, tau))
        return Fx, Fy, Fz, Tx + tau * ax, Ty + tau * ay, Tz + tau * r22

    def _derivs(self, s: State):
        out = []
        for n, cnt in self.state_layout:
            if self.digital and n == "amb":
                out += [0.0] * cnt
            else:
                out += self.effects[n].derivatives(s)
        out.append(s.omega)
        return out

    # running -------------------------------------------------------------------------
    def _callback_factory(self, profile: SpeedProfile):
        s = State()
        body, ctrl0, n = self.body, self.ctrl0, self.n_states
        profile_at = profile.at
        held = self._held

        def cb(m, d):
            th_ref, w_ref, r22 = self._state(s, d.time, d.qpos, d.qvel, d.act[self.act0:self.act0 + n], profile_at)
            if held is not None and held[0] is not None:
                s.reading, s.states["amb"] = held[0], held[1]
            d.xfrc_applied[body] = self._wrench(s, th_ref, w_ref, r22)
            d.ctrl[ctrl0:ctrl0 + n] = self._derivs(s)
        return cb, s

    def initial_state(self, profile: SpeedProfile, steady: bool = True):
        """Levitated equilibrium under gravity, plus (``steady``) the harmonic steady state
        at the start speed: (qpos 7, qvel 6, act) at the profile's first instant."""
        from twin.harmonic import SteadyState

        t0 = profile.t_start
        th0, w0, _, _, f0 = profile.at(t0)
        qpos = np.array([0, 0, 0, math.cos(th0 / 2), 0, 0, math.sin(th0 / 2)], float)
        qvel = np.array([0, 0, 0, 0, 0, w0], float)
        act = np.zeros(self.n_states)
        act[-1] = th0
        lin_eff = {k: v for k, v in self.effects.items() if k != "touchdown"}
        self.start_note = "levitated"
        if w0 > 0 and steady:
            ss = SteadyState(self.machine, lin_eff, w0, f0, theta0=th0 - w0 * t0)
            orbit = ss.states(t0 + np.linspace(0, 2 * np.pi / w0, 64))
            reach = max(np.max(np.hypot(orbit[0] + z * orbit[2], orbit[1] + z * orbit[3])) for z in self.z_backup)
            if reach > 0.8 * self.clearance:
                self.start_note = (f"levitated: the steady orbit ({reach * 1e6:.0f} um) would reach "
                                   f"the backup clearance")
                steady = False
        if w0 > 0 and steady:
            self.start_note = "steady state"
            X = ss.states([t0])[:, 0]
            x, y, px, py = X[0:4]
            vx, vy, vpx, vpy = X[4:8]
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
            amb_states = np.column_stack([X[8:12], X[12:16]]).ravel()  # int, filt per radial axis
            act[0:8] = amb_states
        act[:self.n_states - 1] += self._preload(profile)
        return qpos, qvel, act

    def _preload(self, profile) -> np.ndarray:
        """Controller states that carry gravity at the centred rotor (integrators preloaded)."""
        m = self.model
        g = np.array(m.opt.gravity) * self.machine["rotor"]["mass"]
        s = State()
        zero = lambda t: (0.0, 0.0, 0.0, 0.0, profile.at(t)[4])
        n_ctrl = self.n_states - 1
        int_idx = [i for i in range(n_ctrl) if self._state_name(i) in self._preloadable]

        def wrench(act):
            qpos = np.array([0, 0, 0, 1, 0, 0, 0], float)
            self._state(s, 0.0, qpos, np.zeros(6), np.append(act, 0.0), zero)
            s.reading = [0.0] * 5
            F = self._wrench(s, 0.0, 0.0, 1.0)
            return np.array([F[0], F[1], F[2], F[3], F[4]])

        base = np.zeros(n_ctrl)
        w0 = wrench(base)
        J = np.empty((5, len(int_idx)))
        for k, i in enumerate(int_idx):
            a = base.copy()
            a[i] = 1.0
            J[:, k] = wrench(a) - w0
        target = -np.array([g[0], g[1], g[2], 0.0, 0.0]) - w0
        sol = np.linalg.lstsq(J, target, rcond=None)[0]
        base[int_idx] = sol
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
            on_block=None, block_s: float = 0.25) -> Result:
        """Integrate from the profile's start to its end; record from t_record on.

        ``start``: "steady" begins in the harmonic steady state of the start speed (a
        machine that has been running), "levitated" at the centred rotor.
        ``on_block(result_so_far, i0, i1)`` is called with each new block of samples
        (every ``block_s`` s of record), for live streaming."""
        if start not in ("steady", "levitated"):
            raise ValueError(f"start must be 'steady' or 'levitated', not {start!r}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        qpos, qvel, act = self.initial_state(profile, steady=start == "steady")
        d.time = profile.t_start
        d.qpos[self.qadr:self.qadr + 7] = qpos
        d.qvel[self.vadr:self.vadr + 6] = qvel
        d.act[self.act0:self.act0 + self.n_states] = act
        self._held = [None, None] if self.digital else None
        cb, s = self._callback_factory(profile)
        dt = m.opt.timestep
        n_total = int(round((profile.t_end - profile.t_start) / dt))
        n_skip = int(round((t_record - profile.t_start) / dt))
        n_samples = max(0, (n_total - n_skip) // self.steps_per_sample)
        rec = _Recorder(self, n_samples)
        rec.t_record = t_record
        ctrl_steps = self.steps_per_tick if self.digital else None
        base = math.gcd(self.steps_per_sample, ctrl_steps) if self.digital else self.steps_per_sample
        bar = _Progress(self.opt.progress, n_total)
        contact_on = False
        step = 0
        sent, block_n = 0, max(1, int(round(block_s * self.opt.fs)))
        mujoco.set_mjcb_control(cb)
        try:
            while step < n_total:
                if self.digital and step % ctrl_steps == 0:
                    self._digital_tick(s, profile, ctrl_steps * dt)
                if step >= n_skip and (step - n_skip) % self.steps_per_sample == 0 and rec.i < n_samples:
                    rec.sample(s, profile)
                    if on_block is not None and (rec.i - sent >= block_n or rec.i == n_samples):
                        on_block(rec.result(), sent, rec.i)
                        sent = rec.i
                nstep = min(base - step % base, n_total - step)
                mujoco.mj_step(m, d, nstep)
                step += nstep
                self._check(d, rec)   # MuJoCo resets silently on instability: look every chunk
                if step % 2000 < nstep:
                    bar.update(step)
                contact_on = self._watch_touchdown(d, rec, contact_on)
        except SimulationError as e:
            e.result = rec.result()
            raise
        finally:
            mujoco.set_mjcb_control(None)
            bar.close()
        self._check(d, rec)
        return rec.result()

    def _digital_tick(self, s, profile, T):
        """One tick of the discrete PID (Tustin: trapezoidal integral and filter), then a
        zero-order hold: the controller's view (new sample, new states) is held until the
        next tick, so its current is too."""
        d = self.data
        n = self.n_states
        amb = self.effects["amb"]
        self._state(s, d.time, d.qpos, d.qvel, d.act[self.act0:self.act0 + n], profile.at)
        new = list(s.reading)
        if self._held[0] is None:
            st = list(d.act[self.act0:self.act0 + 10])
        else:
            st, prev = self._held[1], self._held[0]
            h = T / (2 * amb.tau_d)
            for a in range(5):
                e0, e1 = amb.K_t * prev[a], amb.K_t * new[a]
                st[2 * a] += 0.5 * T * (e0 + e1)
                st[2 * a + 1] = (st[2 * a + 1] * (1 - h) + h * (e0 + e1)) / (1 + h)
        self._held[0], self._held[1] = new, st

    def _watch_touchdown(self, d, rec, contact_on):
        m = self.model
        q = self.qadr
        x, y = d.qpos[q], d.qpos[q + 1]
        w, a, b, c = d.qpos[q + 3:q + 7]
        r02, r12 = 2 * (a * c + w * b), 2 * (b * c - w * a)
        worst = 0.0
        for j, z in enumerate(self.z_backup):
            X, Y = x + z * r02, y + z * r12
            rad = math.hypot(X, Y)
            worst = max(worst, rad)
            if rad >= self.clearance * (1 - 1e-3) and not rec.touched[j]:
                rec.touched[j] = True
                ev = {"event": "touchdown", "time_s": float(d.time), "bearing": j + 1,
                      "x_m": float(X), "y_m": float(Y), "radius_m": float(rad),
                      "angle_deg": float(math.degrees(math.atan2(Y, X)))}
                rec.events.append(ev)
                if not self.studies_touchdown:
                    raise SimulationError(
                        f"touchdown at t = {d.time:.4f} s on backup bearing {j + 1} at "
                        f"{math.degrees(math.atan2(Y, X)):.0f} deg (radius {rad * 1e6:.0f} um, clearance "
                        f"{self.clearance * 1e6:.0f} um); add the effect 'touchdown' to study it")
        want = self.studies_touchdown and worst > 0.5 * self.clearance
        if want != contact_on:
            if want:
                m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
            else:
                m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        return want

    _WARNINGS = tuple((w, int(getattr(mujoco.mjtWarning, w))) for w in
                      ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL"))

    def _check(self, d, rec):
        bad = [w for w, i in self._WARNINGS if d.warning[i].number > 0]
        q = d.qpos[self.qadr:self.qadr + 3]
        lim = 10 * self.machine["amb"]["gap"]
        if bad or not (abs(q[0]) < lim and abs(q[1]) < lim and abs(q[2]) < lim):
            raise SimulationError(
                f"the simulation diverged at t = {d.time:.4f} s "
                f"({', '.join(bad) or 'rotor left the bearing gap'}); the record up to then is kept")


class _Recorder:
    """Preallocated channels, filled at each sample instant from the same laws the callback uses."""

    def __init__(self, sim: Simulation, n: int):
        self.sim, self.n, self.i = sim, n, 0
        self.t = np.zeros(n)
        self.ch = {k: np.zeros(n) for k in ("x1", "y1", "x2", "y2", "speed_rpm", "slip_hz", "theta")}
        self.force_names = []
        if sim.opt.record_forces:
            for e in sim.force_effects:
                for p in e.planes:
                    for a in ("x", "y") if p != "axial" else ("z",):
                        self.force_names.append(f"force.{e.name}.{p}.{a}")
            for k in self.force_names:
                self.ch[k] = np.zeros(n)
        self.events: list[dict] = []
        self.touched = [False, False]

    def sample(self, s: State, profile):
        sim, d, i = self.sim, self.sim.data, self.i
        n = sim.n_states
        th_ref, w_ref, r22 = sim._state(s, d.time, d.qpos, d.qvel, d.act[sim.act0:sim.act0 + n], profile.at)
        ch = self.ch
        self.t[i] = self.t_record + i / sim.opt.fs
        ch["x1"][i], ch["y1"][i], ch["x2"][i], ch["y2"][i] = s.reading[:4]
        ch["speed_rpm"][i] = s.omega * 30 / math.pi
        ch["slip_hz"][i] = s.slip_hz
        ch["theta"][i] = s.theta
        if self.force_names:
            if sim._held is not None and sim._held[0] is not None:
                s.reading, s.states["amb"] = sim._held[0], sim._held[1]
            k = 0
            for e in sim.force_effects:
                for (_, fx, fy, fz), p in zip(e.force(s), e.planes):
                    if p == "axial":
                        ch[self.force_names[k]][i] = fz
                        k += 1
                    else:
                        ch[self.force_names[k]][i], ch[self.force_names[k + 1]][i] = fx, fy
                        k += 2
        self.i += 1

    def result(self) -> Result:
        n = self.i
        ch = {k: v[:n] for k, v in self.ch.items()}
        ch["keyphasor"] = keyphasor_from_angle(ch["theta"])
        sim = self.sim
        meta = {"machine": sim.machine.source,
                "effects": {k: dict(v.p) for k, v in sim.effects.items()
                            if k != "touchdown" or sim.studies_touchdown},
                "fs": sim.opt.fs, "dt": sim.model.opt.timestep, "controller": sim.opt.controller,
                "start": sim.start_note,
                "complete": n == self.n}
        return Result(self.t[:n], ch, meta, list(self.events))


class _Progress:
    def __init__(self, enabled, total):
        self.on = sys.stderr.isatty() if enabled is None else enabled
        self.total, self.t0 = max(total, 1), time.monotonic()

    def update(self, k):
        if not self.on:
            return
        f = k / self.total
        el = time.monotonic() - self.t0
        eta = el / f - el if f > 0 else 0
        bar = "#" * int(30 * f)
        sys.stderr.write(f"\r  simulating [{bar:<30}] {100 * f:5.1f}%  {el:5.1f} s, {eta:5.1f} s left")
        sys.stderr.flush()

    def close(self):
        if self.on:
            self.update(self.total)
            sys.stderr.write("\n")


def simulate(machine, effects=(), rpm=2000.0, duration=1.0, rpm_end=None, settle=3.0,
             options: Options | None = None, on_block=None) -> Result:
    """Run the spindle at constant ``rpm`` (or a ramp to ``rpm_end``) and record ``duration`` s
    after ``settle`` s of settling. Record time starts at 0 with the rotor angle at 0."""
    sim = Simulation(machine, effects, options)
    if rpm_end is None or rpm_end == rpm:
        prof = SpeedProfile.constant(machine, rpm, duration, settle)
    else:
        prof = SpeedProfile.ramp(machine, rpm, rpm_end, duration, settle)
    res = sim.run(prof, t_record=0.0, on_block=on_block)
    res.meta.update({"rpm": rpm, "rpm_end": rpm_end, "duration": duration, "settle": settle})
    return res
