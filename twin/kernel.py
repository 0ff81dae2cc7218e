"""The compiled step: the effects' laws composed into one MuJoCo control callback.

Each effect's ``law(x, p, f, dx)`` is plain Python in the subset numba compiles. The
engine composes the laws of a run into one function, and ``stage`` wraps it with what
every RK4 stage needs: kinematics from qpos, the speed profile, the readings, the drive
torque and the wrench. The result becomes a C callback (``numba.cfunc``) that MuJoCo
calls directly, so no Python runs inside ``mj_step``. The first call of each step
(stage 0, the actual state) also does the work of a sample instant: the digital
controller's tick, the record, and the touchdown watch.

If a law does not compile, the same composition runs as a Python callback (slow but
the same numbers): see ``Kernel.compiled``.

The callback finds its arrays through the ``mjData*`` it gets: the addresses of qpos,
qvel, act, ctrl, xfrc_applied and userdata sit at fixed offsets of the mjData struct
(found once per process by matching known addresses, and checked for every new
``MjData``), and ``userdata`` holds the addresses of the engine's own blocks.
"""
from __future__ import annotations

import ctypes
import math
import warnings

import mujoco
import numpy as np

from twin.mjcf import N_USERDATA
from twin.effects.base import N_COMMON, OMEGA, R02, R12, R22, READ, SLIP_ANGLE, SLIP_HZ, T, THETA, ALPHA, X, Y, Z

try:
    import numba
    from llvmlite import ir
    from numba import carray, types
    from numba.core import cgutils
    from numba.extending import intrinsic
except ImportError:   # the interpreted path still works
    numba = None

# common float block P -------------------------------------------------------------
P_ZS1, P_ZS2, P_ZB1, P_ZB2, P_CLEAR, P_JP, P_BW, P_TAUMAX, P_T0, P_H, P_WORST, P_TICK, P_KT, P_TAUD = range(14)
P_COMMON = 16
# common int block I ---------------------------------------------------------------
(I_QADR, I_VADR, I_ACT0, I_CTRL0, I_BODY, I_NSTATES, I_AMB, I_DIGITAL, I_RUN, I_CALL,
 I_TICK, I_SAMPLE, I_SKIP, I_NREC, I_IREC, I_HELD, I_NROWS, I_NOREAD) = range(18)
N_I = 20
REC_FIXED = ("x1", "y1", "x2", "y2", "speed_rpm", "slip_hz", "theta")  # then fx, fy, fz per force row
STAGES_PER_STEP = 4    # MuJoCo's RK4 calls the control callback once per stage


# the law of one stage (numba-compiled or interpreted) --------------------------------
def profile_at(prof, t0, h, t):
    """(theta, omega, alpha, slip angle, slip) of the tabulated profile at t (see twin.profile)."""
    n = prof.shape[1]
    if h > 0.0:
        i = int((t - t0) / h)
    else:
        i = np.searchsorted(prof[0], t, side="right") - 1
    i = 0 if i < 0 else (n - 1 if i >= n else i)
    tau = t - prof[0, i]
    w, a, f, df = prof[1, i], prof[2, i], prof[4, i], prof[5, i]
    return (prof[3, i] + w * tau + 0.5 * a * tau * tau, w + a * tau, a,
            prof[6, i] + math.pi * (f * tau + 0.5 * df * tau * tau), f + df * tau)


def stage(t, qpos, qvel, act, ctrl, xfrc, x, F, DX, P, I, prof, held, rec, ev, laws):
    """One evaluation of the twin's laws at time t: writes xfrc (body wrench) and ctrl (state rates)."""
    q, v, a0, ns = I[I_QADR], I[I_VADR], I[I_ACT0], I[I_NSTATES]
    first, step = False, 0
    if I[I_RUN] == 1:
        c = I[I_CALL]
        I[I_CALL] = c + 1
        if c % STAGES_PER_STEP == 0:
            first, step = True, c // STAGES_PER_STEP
    # kinematics: centre, spin axis (third column of the rotation), angle, speed
    x[T] = t
    x[X], x[Y], x[Z] = qpos[q], qpos[q + 1], qpos[q + 2]
    w, qa, qb, qc = qpos[q + 3], qpos[q + 4], qpos[q + 5], qpos[q + 6]
    x[R02], x[R12], x[R22] = 2 * (qa * qc + w * qb), 2 * (qb * qc - w * qa), 1 - 2 * (qa * qa + qb * qb)
    x[THETA] = act[a0 + ns - 1]
    x[OMEGA] = qvel[v + 5]
    th_ref, w_ref, alpha, slip_angle, slip = profile_at(prof, P[P_T0], P[P_H], t)
    x[ALPHA], x[SLIP_ANGLE], x[SLIP_HZ] = alpha, slip_angle, slip
    for k in range(ns - 1):
        x[N_COMMON + k] = act[a0 + k]
    x[READ], x[READ + 1] = x[X] + P[P_ZS1] * x[R02], x[Y] + P[P_ZS1] * x[R12]
    x[READ + 2], x[READ + 3] = x[X] + P[P_ZS2] * x[R02], x[Y] + P[P_ZS2] * x[R12]
    x[READ + 4] = x[Z]
    if I[I_NOREAD] == 0:
        laws(x, P, F, DX, 0)                # reading laws
    if first:
        _watch(x, P, ev)
        if I[I_DIGITAL] == 1 and step % I[I_TICK] == 0:
            _tick(x, P, I, held)
        for r in range(5):                  # DX's reading slots keep what the probes read, for the record
            DX[READ + r] = x[READ + r]
    if I[I_DIGITAL] == 1 and I[I_HELD] == 1:   # zero-order hold: the controller's view is held
        for r in range(5):
            x[READ + r] = held[r]
        for k in range(10):
            x[I[I_AMB] + k] = held[5 + k]
    for r in range(F.shape[0]):
        F[r, 0] = F[r, 1] = F[r, 2] = F[r, 3] = 0.0
    laws(x, P, F, DX, 1)                    # force laws and state rates
    ax, ay, az = x[R02], x[R12], x[R22]
    Fx = Fy = Fz = Tx = Ty = Tz = 0.0
    for r in range(F.shape[0]):
        zeta, fx, fy, fz = F[r, 0], F[r, 1], F[r, 2], F[r, 3]
        rx, ry, rz = zeta * ax, zeta * ay, zeta * az
        Fx += fx
        Fy += fy
        Fz += fz
        Tx += ry * fz - rz * fy
        Ty += rz * fx - rx * fz
        Tz += rx * fy - ry * fx
    # the drive about the spin axis: angle follower, or torque-limited speed control
    bw = P[P_BW]
    tau = P[P_JP] * (x[ALPHA] + 2 * bw * (w_ref - x[OMEGA]) + bw * bw * (th_ref - x[THETA]))
    tm = P[P_TAUMAX]
    tau = -tm if tau < -tm else (tm if tau > tm else tau)
    b = 6 * I[I_BODY]
    xfrc[b], xfrc[b + 1], xfrc[b + 2] = Fx, Fy, Fz
    xfrc[b + 3], xfrc[b + 4], xfrc[b + 5] = Tx + tau * ax, Ty + tau * ay, Tz + tau * az
    c0 = I[I_CTRL0]
    for k in range(ns - 1):
        ctrl[c0 + k] = DX[N_COMMON + k]
    if I[I_DIGITAL] == 1:
        for k in range(10):
            ctrl[c0 + I[I_AMB] - N_COMMON + k] = 0.0
    ctrl[c0 + ns - 1] = x[OMEGA]
    if first:
        _record(x, F, DX, I, rec, step)


def _watch(x, P, ev):
    """Largest radius at the backup bearings, and the first instant each is reached."""
    for j in range(2):
        z = P[P_ZB1 + j]
        bx, by = x[X] + z * x[R02], x[Y] + z * x[R12]
        rad = math.sqrt(bx * bx + by * by)
        if rad > P[P_WORST]:
            P[P_WORST] = rad
        if rad >= P[P_CLEAR] * (1 - 1e-3) and ev[j, 0] == 0.0:
            ev[j, 0], ev[j, 1], ev[j, 2], ev[j, 3] = 1.0, x[T], bx, by


def _tick(x, P, I, held):
    """Discrete PID (Tustin: trapezoidal integral and filter) on the new sample."""
    T_s, K_t, tau_d = P[P_TICK], P[P_KT], P[P_TAUD]
    o = I[I_AMB]
    if I[I_HELD] == 0:
        for k in range(10):
            held[5 + k] = x[o + k]
    else:
        h = T_s / (2 * tau_d)
        for a in range(5):
            e0, e1 = K_t * held[a], K_t * x[READ + a]
            held[5 + 2 * a] += 0.5 * T_s * (e0 + e1)
            held[6 + 2 * a] = (held[6 + 2 * a] * (1 - h) + h * (e0 + e1)) / (1 + h)
    for a in range(5):
        held[a] = x[READ + a]
    I[I_HELD] = 1


def _record(x, F, DX, I, rec, step):
    i = I[I_IREC]
    if step < I[I_SKIP] or (step - I[I_SKIP]) % I[I_SAMPLE] != 0 or i >= I[I_NREC]:
        return
    for r in range(4):
        rec[r, i] = DX[READ + r]
    rec[4, i] = x[OMEGA] * 30 / math.pi
    rec[5, i] = x[SLIP_HZ]
    rec[6, i] = x[THETA]
    for r in range(I[I_NROWS]):
        rec[7 + 3 * r, i], rec[8 + 3 * r, i], rec[9 + 3 * r, i] = F[r, 1], F[r, 2], F[r, 3]
    I[I_IREC] = i + 1


# composition ---------------------------------------------------------------------------
def compose(calls):
    """The source of ``laws(x, P, F, DX, phase)`` calling each law on its own slices.

    ``calls``: (name, phase, p0, p1, r0, r1) per law; phase 0 = reading laws, 1 = the rest.
    All laws share the vectors x (state) and DX (rates of the states)."""
    lines = ["def laws(x, P, F, DX, phase):"]
    for ph in (0, 1):
        body = [f"        {n}(x, P[{p0}:{p1}], F[{r0}:{r1}], DX)" for n, p, p0, p1, r0, r1 in calls if p == ph]
        if body:
            lines += [f"    if phase == {ph}:", *body]
    lines.append("    return")
    return "\n".join(lines)


def _njit(fn):
    """Compile a module-level function, cached on disk."""
    return numba.njit(cache=True, error_model="numpy")(fn)


def _jit(fn):
    """Compile a function made at run time (not cacheable)."""
    return numba.njit(error_model="numpy")(fn)


if numba is not None:
    profile_at = _njit(profile_at)
    _watch, _tick, _record = _njit(_watch), _njit(_tick), _njit(_record)
    stage_jit = _jit(stage)

    @intrinsic
    def _as_pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)
        return types.voidptr(types.int64), codegen

    @intrinsic
    def _as_address(typingctx, pointer):
        def codegen(context, builder, signature, args):
            return builder.ptrtoint(args[0], ir.IntType(64))
        return types.int64(types.voidptr), codegen


# the mjData struct ---------------------------------------------------------------------
_FIELDS = ("qpos", "qvel", "act", "ctrl", "xfrc_applied", "userdata")
_OFFSETS: dict[str, int] | None = None
_PROBE_XML = """<mujoco><size nuserdata="3"/>
  <worldbody><body><freejoint/><geom size="0.1"/><site name="s"/></body></worldbody>
  <actuator><general site="s" dyntype="integrator"/></actuator></mujoco>"""


def _words(d, n):
    return np.ctypeslib.as_array((ctypes.c_uint64 * n).from_address(d._address))


def data_offsets(d) -> dict[str, int] | None:
    """Word offsets of ``time`` and the array pointers in the mjData struct, or None."""
    global _OFFSETS
    if _OFFSETS is None:
        m = mujoco.MjModel.from_xml_string(_PROBE_XML)
        probe = mujoco.MjData(m)
        probe.time = 1234.56789012345
        want = {f: getattr(probe, f).ctypes.data for f in _FIELDS}
        found: dict[str, int] = {}
        n = 512
        while len(found) < len(want) + 1 and n <= 1 << 17:
            w = _words(probe, n)
            for f, adr in want.items():
                hit = np.nonzero(w == adr)[0]
                if f not in found and len(hit):
                    found[f] = int(hit[0])
            hit = np.nonzero(w.view(np.float64) == probe.time)[0]
            if "time" not in found and len(hit):
                found["time"] = int(hit[0])
            n *= 2
        _OFFSETS = found if len(found) == len(want) + 1 else {}
    if not _OFFSETS:
        return None
    w = _words(d, max(_OFFSETS.values()) + 1)
    ok = all(int(w[_OFFSETS[f]]) == getattr(d, f).ctypes.data for f in _FIELDS)
    ok = ok and float(w.view(np.float64)[_OFFSETS["time"]]) == d.time
    return dict(_OFFSETS) if ok else None


def _make_callback(laws, off):
    """A C callback void(const mjModel*, mjData*) running ``stage`` on the arrays of ``d``."""
    o_t, o_qp, o_qv, o_act, o_ctrl, o_x, o_ud = (off["time"], off["qpos"], off["qvel"], off["act"],
                                                 off["ctrl"], off["xfrc_applied"], off["userdata"])
    n_w = max(off.values()) + 1
    f64, i64 = np.float64, np.int64

    @numba.cfunc(types.void(types.voidptr, types.voidptr), error_model="numpy")
    def callback(m, d):
        w = carray(d, n_w, i64)
        t = carray(d, n_w, f64)[o_t]
        u = carray(_as_pointer(w[o_ud]), N_USERDATA, i64)
        if u[5] == 0:   # userdata cleared: MuJoCo reset the data after an instability
            return
        nq, nv, na, nu, nb = u[0], u[1], u[2], u[3], u[4]
        stage_jit(t, carray(_as_pointer(w[o_qp]), nq, f64), carray(_as_pointer(w[o_qv]), nv, f64),
              carray(_as_pointer(w[o_act]), na, f64), carray(_as_pointer(w[o_ctrl]), nu, f64),
              carray(_as_pointer(w[o_x]), 6 * nb, f64),
              carray(_as_pointer(u[5]), u[6], f64), carray(_as_pointer(u[7]), (u[8], 4), f64),
              carray(_as_pointer(u[9]), u[6], f64), carray(_as_pointer(u[10]), u[11], f64),
              carray(_as_pointer(u[12]), N_I, i64), carray(_as_pointer(u[13]), (7, u[14]), f64),
              carray(_as_pointer(u[15]), 15, f64), carray(_as_pointer(u[16]), (u[17], u[18]), f64),
              carray(_as_pointer(u[19]), (2, 4), f64), laws)

    return callback


class Kernel:
    """The composed laws of one set of effects, and the blocks they work on.

    ``laws``: (name, function, phase, params, rows) per law, in call order.
    ``compiled`` tells whether MuJoCo calls native code (numba) or a Python callback;
    ``why_interpreted`` says why not."""

    def __init__(self, laws, n_x: int, compiled: bool = True):
        self.n_x = n_x
        self.P = np.zeros(P_COMMON + sum(len(p) for _, _, _, p, _ in laws))
        self.I = np.zeros(N_I, np.int64)
        self.x, self.DX = np.zeros(n_x), np.zeros(n_x)
        self.F = np.zeros((max(1, sum(r for *_, r in laws)), 4))
        self.held, self.ev = np.zeros(15), np.zeros((2, 4))
        self.rec = np.zeros((1, 1))
        self.prof = np.zeros((7, 2))
        calls, p0, r0 = [], P_COMMON, 0
        for k, (name, fn, phase, params, rows) in enumerate(laws):
            self.P[p0:p0 + len(params)] = params
            calls.append((f"law_{k}", phase, p0, p0 + len(params), r0, r0 + rows))
            p0, r0 = p0 + len(params), r0 + rows
        self.source = compose(calls)
        key = (self.source, tuple(fn for _, fn, *_ in laws), compiled)
        if key not in _COMPOSED:
            _COMPOSED[key] = _Composition(self.source, [(name, fn, rows) for name, fn, _, _, rows in laws],
                                          compiled)
        self._composition = _COMPOSED[key]
        self.compiled = self._composition.compiled
        self.why_interpreted = self._composition.why_interpreted
        self.laws = self._composition.laws
        self.stage = stage_jit if self.compiled else stage

    def evaluate(self, t, qpos, qvel, act, ctrl, xfrc):
        """Run one stage on the given arrays (no counters, no record): for set-up and checks."""
        run = self.I[I_RUN]
        self.I[I_RUN] = 0
        try:
            self.stage(t, qpos, qvel, act, ctrl, xfrc, self.x, self.F, self.DX, self.P, self.I,
                       self.prof, self.held, self.rec, self.ev, self.laws)
        finally:
            self.I[I_RUN] = run

    def install(self, m, d):
        """Point d.userdata at the blocks; return the callback for ``mujoco.set_mjcb_control``."""
        if self.compiled:
            off = data_offsets(d)
            if off is not None and m.nuserdata >= N_USERDATA:
                self._write_userdata(m, d)
                return self._composition.callback(off).ctypes
            warnings.warn("twin: unexpected mjData layout; the laws run interpreted (slow)")
        arrays = (self.x, self.F, self.DX, self.P, self.I, self.prof, self.held, self.rec, self.ev,
                  self.laws)
        stage_fn = self.stage

        def callback(m, d):
            stage_fn(d.time, d.qpos, d.qvel, d.act, d.ctrl, d.xfrc_applied.reshape(-1), *arrays)
        return callback

    def _write_userdata(self, m, d):
        u = d.userdata.view(np.int64)
        u[:] = 0
        u[0:5] = m.nq, m.nv, m.na, m.nu, m.nbody
        u[5], u[6] = self.x.ctypes.data, self.n_x
        u[7], u[8] = self.F.ctypes.data, self.F.shape[0]
        u[9] = self.DX.ctypes.data
        u[10], u[11] = self.P.ctypes.data, len(self.P)
        u[12] = self.I.ctypes.data
        u[13], u[14] = self.prof.ctypes.data, self.prof.shape[1]
        u[15] = self.held.ctypes.data
        u[16], u[17], u[18] = self.rec.ctypes.data, self.rec.shape[0], self.rec.shape[1]
        u[19] = self.ev.ctypes.data


class _LawDoesNotCompile(Exception):
    pass


class _Composition:
    """The compiled (or interpreted) ``laws`` of one structure of laws, shared by every
    run with that structure: the numbers live in P, so a fit's trials compile nothing."""

    def __init__(self, source, laws, compiled: bool = True):
        self.why_interpreted = ("" if compiled else "asked for (Options.compiled = False)") if numba is not None \
            else "numba is not installed"
        functions = [fn for _, fn, _ in laws]
        if not self.why_interpreted:
            try:
                functions = [_compiled_law(name, fn, rows) for name, fn, rows in laws]
            except _LawDoesNotCompile as e:
                self.why_interpreted = str(e)
                warnings.warn(f"twin: {e}; the laws run interpreted (slow)")
        self.compiled = not self.why_interpreted
        namespace = {f"law_{k}": fn for k, fn in enumerate(functions)}
        exec(compile(source, "<twin laws>", "exec"), namespace)
        self.laws = _jit(namespace["laws"]) if self.compiled else namespace["laws"]
        self._callbacks = {}

    def callback(self, off):
        key = tuple(sorted(off.items()))
        if key not in self._callbacks:
            self._callbacks[key] = _make_callback(self.laws, off)
        return self._callbacks[key]


_COMPOSED: dict = {}
_JITTED: dict = {}


def _compiled_law(name, fn, rows):
    """The law compiled by numba (cached on disk), checked on scratch arrays now."""
    if fn not in _JITTED:
        jitted = _njit(fn)
        try:
            jitted(np.zeros(64), np.zeros(256), np.zeros((rows, 4)), np.zeros(64))
        except Exception as e:
            raise _LawDoesNotCompile(f"the law of {name!r} does not compile with numba "
                                     f"({type(e).__name__})") from e
        _JITTED[fn] = jitted
    return _JITTED[fn]
