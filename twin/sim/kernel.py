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

Each composition is written as a small module to the cache folder (``cache_dir``),
named by a hash of its text and of twin's and the laws' sources, and numba keeps its
compiled callback there: a new process loads it in ~0.3 s instead of compiling (~4 s),
and an edited law or helper makes a new composition, never a stale one.

The callback finds its arrays through the ``mjData*`` it gets: the addresses of qpos,
qvel, act, ctrl, xfrc_applied and userdata sit at fixed offsets of the mjData struct
(found once per process by matching known addresses, and checked for every new
``MjData``), and ``userdata`` holds the addresses of the engine's own blocks.
"""
from __future__ import annotations

import ctypes
import inspect
import math
import os
import warnings
from contextlib import contextmanager
from pathlib import Path

import mujoco
import numpy as np

from twin.sim.mjcf import N_USERDATA
from twin.effects.base import (ALPHA, N_COMMON, OMEGA, R02, R12, R22, READ, SLIP_ANGLE, SLIP_HZ, T, THETA, X, Y, Z,
                               helper, station)

try:
    import numba
    from numba import carray, types
    from numba.core import cgutils
    from numba.extending import intrinsic
except ImportError:   # the interpreted path still works
    numba = None

# The blocks the compiled step works on. Their one-letter names are the ABI the generated
# module and the laws share (a law's signature is law(x, p, f, dx)):
#   x   the state vector (twin.core.state);  DX  the rates of x's states (and the raw readings);
#   F   force rows (zeta m, fx, fy, fz N), one per plane of each force law;
#   P   floats: the common ones at P_* below, then each law's parameters;
#   I   integers: the common ones at I_* below (indices, counters, switches).
# common float block P -------------------------------------------------------------
# z of probes 1, 2 and backup bearings 1, 2 m, backup clearance m, J_polar kg m^2, drive
# bandwidth rad/s and torque limit N m, the profile's start and step s, the largest radius at
# the backup bearings since Python last looked m, the digital tick s, its K_t V/m and tau_d s
P_ZS1, P_ZS2, P_ZB1, P_ZB2, P_CLEAR, P_JP, P_BW, P_TAUMAX, P_T0, P_H, P_WORST, P_TICK, P_KT, P_TAUD = range(14)
P_COMMON = 16
# common int block I ---------------------------------------------------------------
# qpos/qvel address of the rotor's joint, first state activation and ctrl, rotor body, states;
# AMB states' offset in x, digital?, in a run?, calls so far, steps per tick and per sample,
# steps before the record, samples wanted and taken, hold filled?, force rows recorded, no
# reading laws (set-up)?
(I_QADR, I_VADR, I_ACT0, I_CTRL0, I_BODY, I_NSTATES, I_AMB, I_DIGITAL, I_RUN, I_CALL,
 I_TICK, I_SAMPLE, I_SKIP, I_NREC, I_IREC, I_HELD, I_NROWS, I_NOREAD) = range(18)
N_I = 20
REC_FIXED = ("x1", "y1", "x2", "y2", "speed_rpm", "slip_hz", "theta")  # then fx, fy, fz per force row
STAGES_PER_STEP = 4    # MuJoCo's RK4 calls the control callback once per stage
AMB_STATES = 10        # integral and filter state of the five AMB axes (twin.effects.amb)
N_PROBES = 5           # readings x1, y1, x2, y2, z


# the law of one stage (numba-compiled or interpreted) --------------------------------
def _inlined(fn):
    """A step of ``stage`` compiled into it (numba's inline="always"). LLVM inlines the small
    steps (plain ``helper``s) by itself but left these out of line, and a call in every
    stage cost ~3% of a step. Compiled, stage calls only the laws,
    _tick and _record (tests/test_kernel.py checks it)."""
    if numba is None:
        return fn
    return numba.njit(error_model="numpy", inline="always")(fn)


def stage(t, qpos, qvel, act, ctrl, xfrc, x, F, DX, P, I, profile, held, record, touchdown, laws):
    """One evaluation of the twin's laws at time t: writes xfrc (body wrench) and ctrl (state rates).

    ``profile``: the speed profile's table; ``held``: the digital controller's held view;
    ``record``: the record's channels by sample; ``touchdown``: the backup-bearing watch.
    The C callback passes the blocks in this order (_CALLBACK_SOURCE)."""
    first, step = _count_call(I)
    _read_kinematics(t, qpos, qvel, act, x, I)
    theta_ref, omega_ref = _follow_profile(profile, P, t, x)
    _read_probes(x, P)
    if I[I_NOREAD] == 0:
        laws(x, P, F, DX, 0)                # reading laws
    if first:
        _sample_instant(x, DX, P, I, held, touchdown, step)
    _hold_controller_view(x, I, held)
    _clear_forces(F)
    laws(x, P, F, DX, 1)                    # force laws and state rates
    _write_wrench(x, F, P, I, xfrc, theta_ref, omega_ref)
    _write_rates(x, DX, I, ctrl)
    if first:
        _record(x, F, DX, I, record, step)


_STAGE_SOURCE = inspect.getsource(stage)   # read now, while the file is the one loaded


@helper
def _count_call(I):
    """Count the call during a run; (first stage of a step?, step number)."""
    if I[I_RUN] != 1:
        return False, 0
    call = I[I_CALL]
    I[I_CALL] = call + 1
    if call % STAGES_PER_STEP == 0:
        return True, call // STAGES_PER_STEP
    return False, 0


@_inlined
def _read_kinematics(t, qpos, qvel, act, x, I):
    """Time, centre, spin axis (third column of the rotation), angle and speed, and the
    effects' states, into x."""
    qadr, vadr, act0, n_states = I[I_QADR], I[I_VADR], I[I_ACT0], I[I_NSTATES]
    x[T] = t
    x[X], x[Y], x[Z] = qpos[qadr], qpos[qadr + 1], qpos[qadr + 2]
    qw, qx, qy, qz = qpos[qadr + 3], qpos[qadr + 4], qpos[qadr + 5], qpos[qadr + 6]
    x[R02], x[R12], x[R22] = 2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)
    x[THETA] = act[act0 + n_states - 1]
    x[OMEGA] = qvel[vadr + 5]
    for k in range(n_states - 1):
        x[N_COMMON + k] = act[act0 + k]


@helper
def profile_at(table, t0, h, t):
    """(theta, omega, alpha, slip angle, slip) of the tabulated profile at t (see twin.core.profile)."""
    n = table.shape[1]
    if h > 0.0:
        i = int((t - t0) / h)
    else:
        i = np.searchsorted(table[0], t, side="right") - 1
    i = 0 if i < 0 else (n - 1 if i >= n else i)
    tau = t - table[0, i]
    w, a, f, df = table[1, i], table[2, i], table[4, i], table[5, i]
    return (table[3, i] + w * tau + 0.5 * a * tau * tau, w + a * tau, a,
            table[6, i] + math.pi * (f * tau + 0.5 * df * tau * tau), f + df * tau)


@helper
def _follow_profile(profile, P, t, x):
    """The profile's acceleration and slip into x; (reference angle, reference speed)."""
    theta_ref, omega_ref, alpha, slip_angle, slip = profile_at(profile, P[P_T0], P[P_H], t)
    x[ALPHA], x[SLIP_ANGLE], x[SLIP_HZ] = alpha, slip_angle, slip
    return theta_ref, omega_ref


@helper
def _read_probes(x, P):
    """What the probes see of the rotor (the reading laws then add to it)."""
    x[READ], x[READ + 1] = station(x, P[P_ZS1])
    x[READ + 2], x[READ + 3] = station(x, P[P_ZS2])
    x[READ + 4] = x[Z]


@_inlined
def _sample_instant(x, DX, P, I, held, touchdown, step):
    """The work of the first stage of a step (the actual state): the touchdown watch, the
    digital controller's tick, and what the probes read kept in DX's reading slots for the record."""
    _watch(x, P, touchdown)
    if I[I_DIGITAL] == 1 and step % I[I_TICK] == 0:
        _tick(x, P, I, held)
    for r in range(N_PROBES):
        DX[READ + r] = x[READ + r]


@helper
def _hold_controller_view(x, I, held):
    """Zero-order hold: a digital controller sees the readings and states of its last tick."""
    if I[I_DIGITAL] == 1 and I[I_HELD] == 1:
        for r in range(N_PROBES):
            x[READ + r] = held[r]
        for k in range(AMB_STATES):
            x[I[I_AMB] + k] = held[N_PROBES + k]


@helper
def _clear_forces(F):
    for r in range(F.shape[0]):
        F[r, 0] = F[r, 1] = F[r, 2] = F[r, 3] = 0.0


@_inlined
def _net_wrench(x, F):
    """Sum of the force rows and their moments about the centre: (Fx, Fy, Fz, Tx, Ty, Tz)."""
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
    return Fx, Fy, Fz, Tx, Ty, Tz


@helper
def _drive_torque(x, P, theta_ref, omega_ref):
    """The drive about the spin axis, N m: J_p (alpha_ref + 2 bw dw + bw^2 dtheta), a critically
    damped follower of bandwidth bw rad/s (twin.sim.engine), torque-limited for the speed drive."""
    bw = P[P_BW]
    tau = P[P_JP] * (x[ALPHA] + 2 * bw * (omega_ref - x[OMEGA]) + bw * bw * (theta_ref - x[THETA]))
    tau_max = P[P_TAUMAX]
    return -tau_max if tau < -tau_max else (tau_max if tau > tau_max else tau)


@_inlined
def _write_wrench(x, F, P, I, xfrc, theta_ref, omega_ref):
    """The body wrench: the force rows and the drive torque, into xfrc_applied."""
    Fx, Fy, Fz, Tx, Ty, Tz = _net_wrench(x, F)
    tau = _drive_torque(x, P, theta_ref, omega_ref)
    ax, ay, az = x[R02], x[R12], x[R22]
    body = 6 * I[I_BODY]
    xfrc[body], xfrc[body + 1], xfrc[body + 2] = Fx, Fy, Fz
    xfrc[body + 3], xfrc[body + 4], xfrc[body + 5] = Tx + tau * ax, Ty + tau * ay, Tz + tau * az


@_inlined
def _write_rates(x, DX, I, ctrl):
    """The states' rates into ctrl (act' = ctrl): the effects' (a digital controller's are
    frozen between ticks) and the rotor angle's."""
    ctrl0, n_states = I[I_CTRL0], I[I_NSTATES]
    for k in range(n_states - 1):
        ctrl[ctrl0 + k] = DX[N_COMMON + k]
    if I[I_DIGITAL] == 1:
        for k in range(AMB_STATES):
            ctrl[ctrl0 + I[I_AMB] - N_COMMON + k] = 0.0
    ctrl[ctrl0 + n_states - 1] = x[OMEGA]


@helper
def _watch(x, P, touchdown):
    """Largest radius at the backup bearings, and the first instant each is reached:
    touchdown[j] = (reached, t s, X m, Y m) of bearing j + 1."""
    for j in range(2):
        bx, by = station(x, P[P_ZB1 + j])
        rad = math.sqrt(bx * bx + by * by)
        if rad > P[P_WORST]:
            P[P_WORST] = rad
        if rad >= P[P_CLEAR] * (1 - 1e-3) and touchdown[j, 0] == 0.0:
            touchdown[j, 0], touchdown[j, 1], touchdown[j, 2], touchdown[j, 3] = 1.0, x[T], bx, by


@helper
def _tick(x, P, I, held):
    """One tick of the discrete PID on the new sample: the continuous law of twin.effects.amb
    (I' = e, w' = (e - w)/tau_d, e = K_t x_s) discretised by Tustin's rule, s -> (2/T)(z-1)/(z+1):
    I_n = I_n-1 + T/2 (e_n-1 + e_n), w_n = ((1 - h) w_n-1 + h (e_n-1 + e_n))/(1 + h), h = T/(2 tau_d).
    T (P_TICK) s, K_t V/m, tau_d s; held = (readings m, then I V s and w V per axis)."""
    T_s, K_t, tau_d = P[P_TICK], P[P_KT], P[P_TAUD]
    amb0 = I[I_AMB]
    if I[I_HELD] == 0:
        for k in range(AMB_STATES):
            held[N_PROBES + k] = x[amb0 + k]
    else:
        h = T_s / (2 * tau_d)
        for a in range(N_PROBES):
            e0, e1 = K_t * held[a], K_t * x[READ + a]
            held[N_PROBES + 2 * a] += 0.5 * T_s * (e0 + e1)
            held[N_PROBES + 2 * a + 1] = (held[N_PROBES + 2 * a + 1] * (1 - h) + h * (e0 + e1)) / (1 + h)
    for a in range(N_PROBES):
        held[a] = x[READ + a]
    I[I_HELD] = 1


@helper
def _record(x, F, DX, I, record, step):
    """One sample of the record, if this step is a sample instant and the record not full."""
    i = I[I_IREC]
    if step < I[I_SKIP] or (step - I[I_SKIP]) % I[I_SAMPLE] != 0 or i >= I[I_NREC]:
        return
    for r in range(4):
        record[r, i] = DX[READ + r]
    record[4, i] = x[OMEGA] * 30 / math.pi
    record[5, i] = x[SLIP_HZ]
    record[6, i] = x[THETA]
    for r in range(I[I_NROWS]):
        record[7 + 3 * r, i], record[8 + 3 * r, i], record[9 + 3 * r, i] = F[r, 1], F[r, 2], F[r, 3]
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


def _jit(fn):
    return numba.njit(error_model="numpy")(fn)


if numba is not None:
    @intrinsic
    def _as_pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)
        return types.voidptr(types.int64), codegen


# The C callback of a composition: ``d`` is the mjData*; its array pointers sit at the
# word offsets O_* (see data_offsets), and userdata holds the sizes of MuJoCo's arrays and
# the addresses and sizes of the blocks (the slots: Kernel._write_userdata).
_CALLBACK_SOURCE = """
def callback(m, d):
    words = carray(d, N_W, np.int64)
    t = carray(d, N_W, np.float64)[O_TIME]
    u = carray(_as_pointer(words[O_USERDATA]), N_USERDATA, np.int64)   # the userdata words
    if u[5] == 0:   # userdata cleared: MuJoCo reset the data after an instability
        return
    f64, i64 = np.float64, np.int64
    stage(t, carray(_as_pointer(words[O_QPOS]), u[0], f64), carray(_as_pointer(words[O_QVEL]), u[1], f64),
          carray(_as_pointer(words[O_ACT]), u[2], f64), carray(_as_pointer(words[O_CTRL]), u[3], f64),
          carray(_as_pointer(words[O_XFRC_APPLIED]), 6 * u[4], f64),
          carray(_as_pointer(u[5]), u[6], f64), carray(_as_pointer(u[7]), (u[8], 4), f64),
          carray(_as_pointer(u[9]), u[6], f64), carray(_as_pointer(u[10]), u[11], f64),
          carray(_as_pointer(u[12]), N_I, i64), carray(_as_pointer(u[13]), (7, u[14]), f64),
          carray(_as_pointer(u[15]), N_PROBES + AMB_STATES, f64),
          carray(_as_pointer(u[16]), (u[17], u[18]), f64), carray(_as_pointer(u[19]), (2, 4), f64))
"""


def composition_source(calls, laws, compiled: bool, offsets: dict | None, cache: bool) -> str:
    """The module text of one composition: the laws, ``stage`` with them bound, and (compiled)
    the C callback. ``laws``: (name, function) per law; a law that is a module-level function
    is imported by name, others must be put in the namespace as law_k before running it."""
    stage_src = _STAGE_SOURCE
    head = "def stage(t, qpos, qvel, act, ctrl, xfrc, x, F, DX, P, I, profile, held, record, touchdown, laws):"
    assert stage_src.startswith(head), "twin.sim.kernel.stage's signature changed: update composition_source"
    stage_src = head.replace(", laws):", "):") + stage_src[len(head):]
    g = globals()
    names = sorted(n for n in stage.__code__.co_names if n in g and n not in ("np", "math"))
    lines = ['"""twin: one composition of effect laws (generated by twin.sim.kernel; do not edit)."""',
             "import math", "", "import numpy as np", "",
             f"from twin.sim.kernel import {', '.join(names)}"]
    for k, (_, fn) in enumerate(laws):
        if _importable(fn):
            lines.append(f"from {fn.__module__} import {fn.__qualname__} as law_{k}")
    lines += ["", compose(calls), "", stage_src]
    if compiled:
        lines += ["from numba import carray, cfunc, njit, types",
                  "from twin.sim.kernel import AMB_STATES, N_I, N_PROBES, N_USERDATA, _as_pointer", ""]
        lines += [f"O_{k.upper()} = {v}" for k, v in sorted(offsets.items())]
        lines += [f"N_W = {max(offsets.values()) + 1}", ""]
        lines += [f'law_{k} = njit(error_model="numpy")(law_{k})' for k in range(len(laws))]
        lines += ['laws = njit(error_model="numpy")(laws)', 'stage = njit(error_model="numpy")(stage)',
                  _CALLBACK_SOURCE,
                  f'callback = cfunc(types.void(types.voidptr, types.voidptr), cache={cache}, '
                  f'error_model="numpy")(callback)', ""]
    return "\n".join(lines)


def _importable(fn) -> bool:
    import sys
    mod = sys.modules.get(getattr(fn, "__module__", None) or "")
    return (mod is not None and "<" not in fn.__qualname__ and getattr(mod, fn.__qualname__, None) is fn
            and getattr(mod, "__file__", None) is not None)


def cache_dir() -> Path | None:
    """Where compiled compositions are kept: $TWIN_CACHE_DIR, else $XDG_CACHE_HOME/twin
    (~/.cache/twin); None if it cannot be written."""
    d = os.environ.get("TWIN_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "twin")
    try:
        Path(d).mkdir(parents=True, exist_ok=True)
        return Path(d) if os.access(d, os.W_OK) else None
    except OSError:
        return None


def _source_fingerprint(laws) -> str:
    """A hash of twin's sources and the laws' modules: a changed law or helper is a new composition."""
    import hashlib

    h = hashlib.sha1(f"{numba.__version__} {mujoco.__version__}".encode())
    files = sorted(Path(__file__).parents[1].rglob("*.py"))   # all of twin: helpers live in core and effects too
    files += sorted({Path(inspect.getfile(fn)) for _, fn in laws if _importable(fn)})
    for f in files:
        h.update(str(f).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


# the mjData struct ---------------------------------------------------------------------
_FIELDS = ("qpos", "qvel", "act", "ctrl", "xfrc_applied", "userdata")
_OFFSETS: dict[str, int] | None = None
_PROBE_XML = """<mujoco><size nuserdata="3"/>
  <worldbody><body><freejoint/><geom size="0.1"/><site name="s"/></body></worldbody>
  <actuator><general site="s" dyntype="integrator"/></actuator></mujoco>"""


def _words(d, n):
    return np.ctypeslib.as_array((ctypes.c_uint64 * n).from_address(d._address))


def data_offsets(d) -> dict[str, int] | None:
    """Word offsets of ``time`` and the array pointers in the mjData struct, or None; checked
    against ``d`` (None: the offsets found in this process)."""
    global _OFFSETS
    if _OFFSETS is None:
        m = mujoco.MjModel.from_xml_string(_PROBE_XML)
        probe = mujoco.MjData(m)
        probe.time = 1234.56789012345
        want = {f: getattr(probe, f).ctypes.data for f in _FIELDS}
        found: dict[str, int] = {}
        # read in small steps and stop at the last field found: mjData is one large
        # (mmap'ed) block, and a read past its end would fault
        step, n = 64, 0
        while len(found) < len(want) + 1 and n < 1 << 17:
            n += step
            w = _words(probe, n)[n - step:]
            for f, adr in want.items():
                hit = np.nonzero(w == adr)[0]
                if f not in found and len(hit):
                    found[f] = n - step + int(hit[0])
            hit = np.nonzero(w.view(np.float64) == probe.time)[0]
            if "time" not in found and len(hit):
                found["time"] = n - step + int(hit[0])
        _OFFSETS = found if len(found) == len(want) + 1 else {}
    if not _OFFSETS:
        return None
    if d is None:
        return dict(_OFFSETS)
    w = _words(d, max(_OFFSETS.values()) + 1)
    ok = all(int(w[_OFFSETS[f]]) == getattr(d, f).ctypes.data for f in _FIELDS)
    ok = ok and float(w.view(np.float64)[_OFFSETS["time"]]) == d.time
    return dict(_OFFSETS) if ok else None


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
        self.held = np.zeros(N_PROBES + AMB_STATES)   # the digital controller's view at its last tick
        self.touchdown = np.zeros((2, 4))             # per backup bearing: (reached, t s, X m, Y m)
        self.record = np.zeros((1, 1))                # the record's channels (REC_FIXED, forces) by sample
        self.profile = np.zeros((7, 2))               # the speed profile's table (twin.core.profile)
        calls, p0, r0 = [], P_COMMON, 0
        for k, (name, fn, phase, params, rows) in enumerate(laws):
            self.P[p0:p0 + len(params)] = params
            calls.append((f"law_{k}", phase, p0, p0 + len(params), r0, r0 + rows))
            p0, r0 = p0 + len(params), r0 + rows
        self.source = compose(calls)
        key = (self.source, tuple(fn for _, fn, *_ in laws), compiled)
        if key not in _COMPOSED:
            _COMPOSED[key] = _Composition(calls, [(name, fn) for name, fn, *_ in laws], compiled)
        self._composition = _COMPOSED[key]
        self.compiled = self._composition.compiled
        self.why_interpreted = self._composition.why_interpreted
        self.stage = self._composition.stage
        self.callback = self._composition.callback   # the numba cfunc (None: interpreted)

    # the engine's settings, by name ---------------------------------------------------
    def set_layout(self, qadr: int, vadr: int, act0: int, ctrl0: int, body: int, n_states: int,
                   steps_per_sample: int):
        """Where the rotor's joint (qpos, qvel addresses), the state actuators (first
        activation, first ctrl, how many) and the rotor body sit in the model, and the
        steps between samples of the record."""
        I = self.I
        I[I_QADR], I[I_VADR], I[I_ACT0], I[I_CTRL0] = qadr, vadr, act0, ctrl0
        I[I_BODY], I[I_NSTATES] = body, n_states
        I[I_SAMPLE] = steps_per_sample

    def set_stations(self, z_sensor: tuple[float, float], z_backup: tuple[float, float], clearance: float):
        """Axial stations of the probes and the backup bearings, m, and the backup clearance, m."""
        P = self.P
        P[P_ZS1], P[P_ZS2] = z_sensor
        P[P_ZB1], P[P_ZB2] = z_backup
        P[P_CLEAR] = clearance

    def set_drive(self, J_polar: float, bandwidth: float, torque_max: float):
        """The drive: polar inertia kg m^2, follower bandwidth rad/s, torque limit N m (inf: none)."""
        self.P[P_JP], self.P[P_BW], self.P[P_TAUMAX] = J_polar, bandwidth, torque_max

    def set_digital(self, amb_offset: int, steps_per_tick: int, tick_s: float, K_t: float, tau_d: float):
        """A digital controller: the AMB states at x[amb_offset:], a tick every steps_per_tick
        steps (tick_s s), sensor gain K_t V/m and derivative filter tau_d s."""
        self.I[I_DIGITAL], self.I[I_AMB], self.I[I_TICK] = 1, amb_offset, steps_per_tick
        self.P[P_TICK], self.P[P_KT], self.P[P_TAUD] = tick_s, K_t, tau_d

    def load_profile(self, profile):
        """The speed profile the rotor follows (a twin.core.profile.SpeedProfile)."""
        self.profile, self.P[P_H] = profile.table()
        self.P[P_T0] = profile.t_start

    # a run --------------------------------------------------------------------------
    def start_run(self, record: np.ndarray, n_skip: int, n_samples: int, n_force_rows: int):
        """Fresh counters, controller hold and touchdown watch; the record goes to ``record``
        from step n_skip on, n_samples samples with n_force_rows force rows."""
        self.record, self.held[:], self.touchdown[:] = record, 0.0, 0.0
        I = self.I
        I[I_SKIP], I[I_NREC], I[I_NROWS] = n_skip, n_samples, n_force_rows
        I[I_CALL] = I[I_IREC] = I[I_HELD] = 0
        self.P[P_WORST] = 0.0

    @contextmanager
    def running(self, m, d):
        """MuJoCo calls the kernel in every stage within the block, counted as a run."""
        mujoco.set_mjcb_control(self.install(m, d))
        self.I[I_RUN] = 1
        try:
            yield self
        finally:
            self.I[I_RUN] = 0
            mujoco.set_mjcb_control(None)

    @contextmanager
    def without_reading_laws(self):
        """Within the block the probes read the rotor as it is (no runout or other reading law)."""
        self.I[I_NOREAD] = 1
        try:
            yield self
        finally:
            self.I[I_NOREAD] = 0

    @property
    def calls(self) -> int:
        """Stages run so far in this run."""
        return int(self.I[I_CALL])

    @property
    def samples_recorded(self) -> int:
        return int(self.I[I_IREC])

    def take_worst_radius(self) -> float:
        """The largest radius at the backup bearings since the last call, m (then reset)."""
        worst = float(self.P[P_WORST])
        self.P[P_WORST] = 0.0
        return worst

    def touchdown_at(self, j: int):
        """(t s, X m, Y m) where the rotor first reached backup bearing j + 1, or None."""
        if not self.touchdown[j, 0]:
            return None
        t, X, Y = self.touchdown[j, 1:4]
        return float(t), float(X), float(Y)

    def evaluate(self, m, d):
        """Run one stage on d's present state (no counters, no record): for set-up and checks.
        It goes through the same callback MuJoCo calls, so it compiles nothing new."""
        run = self.I[I_RUN]
        self.I[I_RUN] = 0
        try:
            cb = self.install(m, d)
            if self.compiled:
                cb(ctypes.c_void_p(m._address), ctypes.c_void_p(d._address))
            else:
                cb(m, d)
        finally:
            self.I[I_RUN] = run

    def install(self, m, d):
        """Point d.userdata at the blocks; return the callback for ``mujoco.set_mjcb_control``."""
        if self.compiled:
            off = data_offsets(d)
            if off == data_offsets(None) and m.nuserdata >= N_USERDATA:
                self._write_userdata(m, d)
                return self.callback.ctypes
            warnings.warn("twin: unexpected mjData layout; the laws run interpreted (slow)")
            self.compiled, self.why_interpreted = False, "unexpected mjData layout"
        arrays = (self.x, self.F, self.DX, self.P, self.I, self.profile, self.held, self.record, self.touchdown)
        stage_fn = self.stage

        def callback(m, d):
            stage_fn(d.time, d.qpos, d.qvel, d.act, d.ctrl, d.xfrc_applied.reshape(-1), *arrays)
        return callback

    def _write_userdata(self, m, d):
        """userdata: 0-4 the sizes of qpos, qvel, act, ctrl and the bodies; then address (and
        size) of x 5-6, F 7-8, DX 9, P 10-11, I 12, profile 13-14, held 15, record 16-18,
        touchdown 19 (read by _CALLBACK_SOURCE)."""
        u = d.userdata.view(np.int64)
        u[:] = 0
        u[0:5] = m.nq, m.nv, m.na, m.nu, m.nbody
        u[5], u[6] = self.x.ctypes.data, self.n_x
        u[7], u[8] = self.F.ctypes.data, self.F.shape[0]
        u[9] = self.DX.ctypes.data
        u[10], u[11] = self.P.ctypes.data, len(self.P)
        u[12] = self.I.ctypes.data
        u[13], u[14] = self.profile.ctypes.data, self.profile.shape[1]
        u[15] = self.held.ctypes.data
        u[16], u[17], u[18] = self.record.ctypes.data, self.record.shape[0], self.record.shape[1]
        u[19] = self.touchdown.ctypes.data


class _Composition:
    """The laws of one structure, bound into ``stage`` (and compiled into ``callback``),
    shared by every run with that structure: the numbers live in P, so a fit's trials
    compile nothing. A compiled composition whose laws are module-level functions is
    written to the cache folder and its callback kept by numba's cache, so a new process
    loads it instead of compiling (~2 s)."""

    def __init__(self, calls, laws, compiled: bool = True):
        self.why_interpreted = "" if compiled else "asked for (Options.compiled = False)"
        if numba is None:
            self.why_interpreted = "numba is not installed"
        offsets = None
        if not self.why_interpreted:
            offsets = data_offsets(None)
            if offsets is None:
                self.why_interpreted = "unexpected mjData layout"
        if not self.why_interpreted:
            try:
                self._build(calls, laws, offsets)
                self.compiled = True
                return
            except Exception as e:
                self.why_interpreted = _which_law_fails(laws) or f"the laws do not compile ({type(e).__name__})"
        if compiled:
            warnings.warn(f"twin: {self.why_interpreted}; the laws run interpreted (slow)")
        self.compiled = False
        ns = {f"law_{k}": fn for k, (_, fn) in enumerate(laws)}
        exec(compile(composition_source(calls, laws, False, None, False), "<twin laws>", "exec"), ns)
        self.stage, self.callback = ns["stage"], None

    def _build(self, calls, laws, offsets):
        import importlib.util
        import sys

        where = cache_dir()
        cacheable = where is not None and all(_importable(fn) for _, fn in laws)
        src = composition_source(calls, laws, True, offsets, cacheable)
        if cacheable:
            import hashlib
            key = hashlib.sha1((src + _source_fingerprint(laws)).encode()).hexdigest()[:20]
            path = where / f"laws_{key}.py"
            if not path.exists():
                from twin.core.files import atomic_write_bytes
                atomic_write_bytes(path, src.encode())
            name = f"twin_laws_{key}"
            spec = importlib.util.spec_from_file_location(name, path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod
            spec.loader.exec_module(mod)
            ns = vars(mod)
        else:
            ns = {f"law_{k}": fn for k, (_, fn) in enumerate(laws)}
            exec(compile(src, "<twin laws>", "exec"), ns)
        self.stage, self.callback = ns["stage"], ns["callback"]


def _which_law_fails(laws) -> str:
    """Name the first law numba cannot compile (on scratch arrays), or ''."""
    for name, fn in laws:
        try:
            _jit(fn)(np.zeros(64), np.zeros(256), np.zeros((8, 4)), np.zeros(64))
        except Exception as e:
            return f"the law of {name!r} does not compile with numba ({type(e).__name__})"
    return ""


_COMPOSED: dict = {}
