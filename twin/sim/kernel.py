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
named by a hash of its text and of the sources it is made of (this module, the laws'
modules and every helper they reach), and numba keeps its compiled callback there: a new
process loads it in ~0.3 s instead of compiling (~4 s), and an edited law or helper makes
a new composition, never a stale one.

The AMB's derivative filters (tau_d = 50 us, the fastest poles of the loop by far) are
integrated exactly, so that they do not set the step (RK4 would need |lambda| dt <= 2.8):
in terms of the filter's output y = (e - w)/tau_d, y' = (u - y)/tau_d with u = de/dt,
the rate of the reading. Write y = u + c: the lag c obeys c' = -c/tau_d - du/dt. At each
stage the kernel takes the stage's own u (the probes' motion from the stage's velocities;
what reading laws add by a central difference along that motion) and c from the exact
solution of its equation for du/dt = P'(t), P a cubic through u at the last step starts
and the stage (``_filter_stage``, ``lag_weights``). In the limit of a fast filter the
rotor then sees the exact derivative at each stage, as RK4 wants, and c, the small part
(tau_d omega of it), carries the cubic's error: at dt = 2e-4 s the first critical speed's
steady state comes out within 1e-7 of the harmonic one (tests/test_exact_filter.py). The
filter state w = e - tau_d y goes into x before the force laws run (the AMB law needs no
change) and into the activation at each step's start; MuJoCo carries it through the step
unchanged.

The probes read along their own axes (``_read_probes``: each bearing's x probe at its
geometry.sensor_angle_deg from the machine's x axis, y 90 degrees further), so the readings,
the controller's states and the record are the probes'; the rows of laws that declare
``actuator_frame`` (the AMB's) are along the coils' axes and are turned into the machine's
frame (``_turn_actuator_rows``) before the wrench and the record. The angles come from the
law that declares ``axes_at`` (the AMB's parameters); with all of them 0 both steps are skipped.

The callback finds its arrays through the ``mjData*`` it gets: the addresses of qpos,
qvel, act, ctrl, xfrc_applied and userdata sit at fixed offsets of the mjData struct
(found once per process by matching known addresses, and checked for every new
``MjData``), and ``userdata`` holds the addresses of the engine's own blocks.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import inspect
import math
import os
import warnings
from contextlib import contextmanager
from pathlib import Path

import mujoco
import numpy as np

from twin.core.catalogue import REGISTRY
from twin.core.progress import notice
from twin.core.result import DISPLACEMENTS
from twin.sim import native
from twin.sim.mjcf import N_USERDATA
from twin.effects.base import (ALPHA, N_COMMON, OMEGA, R02, R12, R22, READ, SLIP_ANGLE, SLIP_HZ, T, THETA, X, Y, Z,
                               compile_helpers, helper, station)

numba = None   # imported when laws are compiled (_numba): a run that links a kept composition does without


def _numba():
    """numba, imported the first time laws are compiled (~0.3 s, which a run that links a kept
    composition does without), the helpers registered with it; None when it is not installed
    (the interpreted path still works)."""
    global numba
    if numba is None:
        try:
            import numba as imported
        except ImportError:
            return None
        numba = imported
        compile_helpers()
        for name in _INLINED:
            globals()[name] = numba.njit(error_model="numpy", inline="always")(globals()[name])
    return numba


def _numba_installed() -> bool:
    import importlib.util

    return numba is not None or importlib.util.find_spec("numba") is not None

# The blocks the compiled step works on. Their one-letter names are the ABI the generated
# module and the laws share (a law's signature is law(x, p, f, dx)):
#   x   the state vector (twin.core.state);  DX  the rates of x's states (and the raw readings);
#   F   force rows (zeta m, fx, fy, fz N), one per plane of each force law;
#   P   floats: the common ones at P_* below, then each law's parameters;
#   I   integers: the common ones at I_* below (indices, counters, switches).
# common float block P -------------------------------------------------------------
# z of probes 1, 2 and backup bearings 1, 2 m, backup clearance m, J_polar kg m^2, drive
# bandwidth rad/s and torque limit N m, the profile's start and step s, the largest radius at
# the backup bearings since Python last looked m, the digital tick s, the controller's K_t V/m
# and tau_d s, the step s; the radial bearings' axes (twin.effects.base.axes_params: turned?,
# cos and sin of the sensor angles of bearings 1, 2, of their actuator angles); where the row
# codes start (after the laws' parameters: per force row 0 = machine frame, j = along bearing
# j's actuator axes)
P_ZS1, P_ZS2, P_ZB1, P_ZB2, P_CLEAR, P_JP, P_BW, P_TAUMAX, P_T0, P_H, P_WORST, P_TICK, P_KT, P_TAUD, P_DT = range(15)
P_AXES, P_CS1, P_CA1, P_ROWS = 15, 16, 20, 24   # P_CS1 + 2 (j - 1): bearing j's sensor (cos, sin); P_CA1 its actuator's
N_AXES = 9
BEARING_PLANES = ("bearing1", "bearing2")   # the planes an actuator_frame law's rows turn at
P_COMMON = 25
# common int block I ---------------------------------------------------------------
# qpos/qvel address of the rotor's joint, first state activation and ctrl, rotor body, states;
# AMB states' offset in x, digital?, in a run?, calls so far, steps per tick and per sample,
# steps before the record, samples wanted and taken, hold filled?, force rows recorded, no
# reading laws (set-up)?, derivative filters integrated exactly (a continuous controller)?,
# the filters' history begun?, reading laws in the composition
(I_QADR, I_VADR, I_ACT0, I_CTRL0, I_BODY, I_NSTATES, I_AMB, I_DIGITAL, I_RUN, I_CALL,
 I_TICK, I_SAMPLE, I_SKIP, I_NREC, I_IREC, I_HELD, I_NROWS, I_NOREAD, I_FILTER, I_PAST, I_NREADING) = range(21)
N_I = 24
REC_FIXED = (*DISPLACEMENTS, "speed_rpm", "slip_hz", "theta")  # then fx, fy, fz per force row
STAGES_PER_STEP = 4    # MuJoCo's RK4 calls the control callback once per stage
AMB_STATES = 10        # integral and filter state of the five AMB axes (twin.effects.amb)
N_PROBES = 5           # readings x1, y1, x2, y2, z
N_HISTORY = 4          # step starts whose reading rates the derivative filters' lag is fitted on (a cubic)
FD_STEP = 1e-6         # s, the central difference of what reading laws add to the readings' rates


# the law of one stage (numba-compiled or interpreted) --------------------------------
def _inlined(fn):
    """A step of ``stage`` compiled into it (numba's inline="always"). LLVM inlines the small
    steps (plain ``helper``s) by itself but left these out of line, and a call in every
    stage cost ~3% of a step. Compiled, stage calls only the laws,
    _tick and _record (tests/test_kernel.py checks it). Plain functions until numba is
    imported (_numba), which compiles them so in this module."""
    _INLINED.add(fn.__name__)
    return fn


_INLINED: set[str] = set()   # the steps of stage numba inlines


def stage(t, qpos, qvel, act, ctrl, xfrc, x, F, DX, P, I, profile, held, record, touchdown, lag, lag_w, XS,
          laws):
    """One evaluation of the twin's laws at time t: writes xfrc (body wrench) and ctrl (state rates).

    ``profile``: the speed profile's table; ``held``: the digital controller's held view;
    ``record``: the record's channels by sample; ``touchdown``: the backup-bearing watch;
    ``lag``, ``lag_w``: the derivative filters' state and weights; ``XS``: scratch states.
    The C callback passes the blocks in this order (_CALLBACK_SOURCE)."""
    k, step = _count_call(I)                # RK4 stage 0-3 (-1 outside a run), step number
    _read_kinematics(t, qpos, qvel, act, x, I)
    theta_ref, omega_ref = _follow_profile(profile, P, t, x)
    exact_filters = k >= 0 and I[I_FILTER] == 1
    if exact_filters:                       # the readings' rates, into XS[0, READ:]
        _motion_rates(x, qpos, qvel, XS, I)
        _read_probes(XS[0], P)              # the probes' motion (the readings are linear in it)
        if I[I_NREADING] > 0 and I[I_NOREAD] == 0:
            for s in range(1, 3):           # with what reading laws add: a central difference
                _shifted(x, XS, s)
                _read_probes(XS[s], P)
                laws(XS[s], P, F, DX, 0)
            _central_difference(XS)
    _read_probes(x, P)
    if I[I_NOREAD] == 0:
        laws(x, P, F, DX, 0)                # reading laws
    if k == 0:
        _sample_instant(x, DX, P, I, held, touchdown, step)
    if exact_filters:
        _filter_stage(x, XS, act, P, I, lag, lag_w, k)
    _hold_controller_view(x, I, held)
    _clear_forces(F)
    laws(x, P, F, DX, 1)                    # force laws and state rates
    _turn_actuator_rows(F, P)
    _write_wrench(x, F, P, I, xfrc, theta_ref, omega_ref)
    _write_rates(x, DX, I, ctrl)
    if k == 0:
        _record(x, F, DX, I, record, step)


_STAGE_SOURCE = inspect.getsource(stage)   # read now, while the file is the one loaded


@helper
def _count_call(I):
    """Count the call during a run: (its RK4 stage 0-3, step number); (-1, 0) outside a run."""
    if I[I_RUN] != 1:
        return -1, 0
    call = I[I_CALL]
    I[I_CALL] = call + 1
    return call % STAGES_PER_STEP, call // STAGES_PER_STEP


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


@_inlined
def _motion_rates(x, qpos, qvel, XS, I):
    """XS[0]: the rates of x's kinematic entries (time, centre, spin axis, angle, speed,
    slip angle) at this stage; the others stay 0 (what reading laws read of them is held)."""
    qadr, vadr = I[I_QADR], I[I_VADR]
    qw, qx, qy, qz = qpos[qadr + 3], qpos[qadr + 4], qpos[qadr + 5], qpos[qadr + 6]
    wx, wy = qvel[vadr + 3], qvel[vadr + 4]   # the free joint's angular velocity is in the rotor's frame
    # d(spin axis)/dt = R (w x e_z) = wy R[:, 0] - wx R[:, 1]
    r00, r10, r20 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy + qw * qz), 2 * (qx * qz - qw * qy)
    r01, r11, r21 = 2 * (qx * qy - qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz + qw * qx)
    v = XS[0]
    v[T] = 1.0
    v[X], v[Y], v[Z] = qvel[vadr], qvel[vadr + 1], qvel[vadr + 2]
    v[R02], v[R12], v[R22] = wy * r00 - wx * r01, wy * r10 - wx * r11, wy * r20 - wx * r21
    v[THETA], v[OMEGA], v[SLIP_ANGLE] = x[OMEGA], x[ALPHA], math.pi * x[SLIP_HZ]


@_inlined
def _shifted(x, XS, s):
    """XS[s] = x moved along its rates XS[0] by FD_STEP (s = 1) or -FD_STEP (s = 2)."""
    d = FD_STEP if s == 1 else -FD_STEP
    for i in range(x.shape[0]):
        XS[s, i] = x[i] + d * XS[0, i]


@helper
def _central_difference(XS):
    """The readings' rates from the readings of the two shifted states."""
    for r in range(N_PROBES):
        XS[0, READ + r] = (XS[1, READ + r] - XS[2, READ + r]) / (2 * FD_STEP)


@_inlined
def _filter_stage(x, XS, act, P, I, lag, lag_w, k):
    """The AMB's derivative filter states w at this stage (k), exactly, into x (see the module's
    docstring): y = u + c, c = C(t) + (c_n - C(t_n)) e^{-(t - t_n)/tau_d}, C the lag on the slow
    solution for a cubic P through u at the step starts and the stage (lag_weights), w = e - tau_d y.

    lag[a] = (c_n - C(t_n), c_n, then u at t_n, t_n - h, ...) of axis a; lag_w = lag_weights.
    At the first stage of a step the history takes u_n, c steps from t_n - h to t_n, and the
    activation gets w_n (held through the step: _write_rates). A run's first step takes c from
    the initial state and a past on its slow solution, du/dt = -c/tau_d."""
    K_t, tau = P[P_KT], P[P_TAUD]
    o = I[I_AMB]
    j = 0 if k == 0 else (1 if k < 3 else 2)   # the stage's time: t_n, t_n + h/2, t_n + h
    for a in range(N_PROBES):
        e, u = K_t * x[READ + a], K_t * XS[0, READ + a]
        if k == 0:
            if I[I_PAST] == 0:
                c = (e - x[o + 2 * a + 1]) / tau - u
                for i in range(N_HISTORY):
                    lag[a, 2 + i] = u + i * P[P_DT] * c / tau
            else:
                for i in range(N_HISTORY - 1, 0, -1):
                    lag[a, 2 + i] = lag[a, 1 + i]
                lag[a, 2] = u
            slow = _lag_at(lag_w, 0, lag, a, u)     # C(t_n), of the history as it now stands
            if I[I_PAST] != 0:
                c = (lag[a, 1] - _lag_at(lag_w, 3, lag, a, u)) * lag_w[3, N_HISTORY] + slow
            lag[a, 1] = c
            lag[a, 0] = c - slow
            act[I[I_ACT0] + o - N_COMMON + 2 * a + 1] = e - tau * (u + c)
        y = u + lag[a, 0] * lag_w[j, N_HISTORY] + _lag_at(lag_w, j, lag, a, u)
        x[o + 2 * a + 1] = e - tau * y
    I[I_PAST] = 1


@helper
def _lag_at(lag_w, j, lag, a, u):
    """C at the time j of lag_weights for axis a: of the history of u at the step starts
    (j = 0, 3), or of the stage's u and the history's newest three (j = 1, 2)."""
    if j == 1 or j == 2:
        c = lag_w[j, 0] * u
        for i in range(1, N_HISTORY):
            c += lag_w[j, i] * lag[a, 1 + i]
        return c
    c = 0.0
    for i in range(N_HISTORY):
        c += lag_w[j, i] * lag[a, 2 + i]
    return c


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
    """What the probes see of the rotor (the reading laws then add to it), each bearing's
    along its own probes' axes: x at the sensor angle from the machine's x axis, y 90
    degrees further."""
    x[READ], x[READ + 1] = station(x, P[P_ZS1])
    x[READ + 2], x[READ + 3] = station(x, P[P_ZS2])
    x[READ + 4] = x[Z]
    if P[P_AXES] != 0.0:
        for j in range(2):
            c, sn = P[P_CS1 + 2 * j], P[P_CS1 + 2 * j + 1]
            bx, by = x[READ + 2 * j], x[READ + 2 * j + 1]
            x[READ + 2 * j], x[READ + 2 * j + 1] = c * bx + sn * by, c * by - sn * bx


@_inlined
def _turn_actuator_rows(F, P):
    """The rows of actuator_frame laws (along bearing j's actuator axes) into the machine's frame."""
    if P[P_AXES] == 0.0:
        return
    r0 = int(P[P_ROWS])
    for r in range(F.shape[0]):
        j = int(P[r0 + r])
        if j > 0:
            c, sn = P[P_CA1 + 2 * (j - 1)], P[P_CA1 + 2 * (j - 1) + 1]
            fx, fy = F[r, 1], F[r, 2]
            F[r, 1], F[r, 2] = c * fx - sn * fy, sn * fx + c * fy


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
    frozen between ticks, the exact derivative filters' held through a step) and the rotor angle's."""
    ctrl0, n_states = I[I_CTRL0], I[I_NSTATES]
    for k in range(n_states - 1):
        ctrl[ctrl0 + k] = DX[N_COMMON + k]
    if I[I_DIGITAL] == 1:
        for k in range(AMB_STATES):
            ctrl[ctrl0 + I[I_AMB] - N_COMMON + k] = 0.0
    if I[I_FILTER] == 1:
        for a in range(N_PROBES):
            ctrl[ctrl0 + I[I_AMB] - N_COMMON + 2 * a + 1] = 0.0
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
    j = i % record.shape[1]   # the whole record, or a ring the engine streams from
    for r in range(4):
        record[r, j] = DX[READ + r]
    record[4, j] = x[OMEGA] * 30 / math.pi
    record[5, j] = x[SLIP_HZ]
    record[6, j] = x[THETA]
    for r in range(I[I_NROWS]):
        record[7 + 3 * r, j], record[8 + 3 * r, j], record[9 + 3 * r, j] = F[r, 1], F[r, 2], F[r, 3]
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
    return _numba().njit(error_model="numpy")(fn)


_COMPILED_LAWS: dict = {}


def compiled_law(fn):
    """A law compiled once per process for every composition that calls it, and kept by
    numba's own cache beside its module when it is a module's function: a new composition
    then compiles only its own glue (~1 s less for the laws of the catalogue)."""
    if fn not in _COMPILED_LAWS:
        _COMPILED_LAWS[fn] = _numba().njit(error_model="numpy", cache=_importable(fn))(fn)
    return _COMPILED_LAWS[fn]


def _pointer_intrinsic():
    """numba's intrinsic that makes an address a pointer (the callback's ``_as_pointer``)."""
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def _as_pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)
        return types.voidptr(types.int64), codegen
    return _as_pointer


def __getattr__(name):
    if name == "_as_pointer":     # what a compiled composition imports: made when numba is
        globals()[name] = _pointer_intrinsic()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
          carray(_as_pointer(u[16]), (u[17], u[18]), f64), carray(_as_pointer(u[19]), (2, 4), f64),
          carray(_as_pointer(u[20]), (N_PROBES, 2 + N_HISTORY), f64),
          carray(_as_pointer(u[21]), (4, N_HISTORY + 1), f64), carray(_as_pointer(u[22]), (3, u[6]), f64))
"""


def composition_source(calls, laws, compiled: bool, offsets: dict | None, cache: bool) -> str:
    """The module text of one composition: the laws, ``stage`` with them bound, and (compiled)
    the C callback. ``laws``: (name, function) per law; a law that is a module-level function
    is imported by name, others must be put in the namespace as law_k before running it."""
    stage_src = _STAGE_SOURCE
    head = ("def stage(t, qpos, qvel, act, ctrl, xfrc, x, F, DX, P, I, profile, held, record, touchdown, lag, lag_w, XS,\n"
            "          laws):")
    assert stage_src.startswith(head), "twin.sim.kernel.stage's signature changed: update composition_source"
    stage_src = head.replace(",\n          laws):", "):") + stage_src[len(head):]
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
                  "from twin.sim.kernel import AMB_STATES, N_HISTORY, N_I, N_PROBES, N_USERDATA, _as_pointer, "
                  "compiled_law", ""]
        lines += [f"O_{k.upper()} = {v}" for k, v in sorted(offsets.items())]
        lines += [f"N_W = {max(offsets.values()) + 1}", ""]
        lines += [f'law_{k} = compiled_law(law_{k})' for k in range(len(laws))]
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
    """A hash of the sources a composition is made of (_reached_files): a changed law or
    helper is a new composition, an edit elsewhere in twin is not."""
    import hashlib

    import importlib.metadata

    h = hashlib.sha1(f"{importlib.metadata.version('numba')} {mujoco.__version__}".encode())
    package = Path(__file__).resolve().parents[1]
    for f in sorted(_reached_files([fn for _, fn in laws] + [stage])):
        # twin's own files by their place in the package: another checkout of the same sources shares the cache
        h.update(str(f.relative_to(package.parent) if f.is_relative_to(package) else f).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _reached_files(functions) -> set[Path]:
    """The files of the functions, and of every function, numba helper and module they reach
    through their global names (a law's module, the helpers it calls and theirs)."""
    files, seen, todo = {Path(__file__).resolve()}, set(), list(functions)
    while todo:
        fn = todo.pop()
        fn = getattr(fn, "py_func", fn)                     # a numba dispatcher's Python function
        code = getattr(fn, "__code__", None)
        if code is None or id(fn) in seen:
            continue
        seen.add(id(fn))
        with contextlib.suppress(TypeError, OSError):
            files.add(Path(inspect.getfile(fn)).resolve())
        names = set(code.co_names).union(*(c.co_names for c in code.co_consts if inspect.iscode(c)))
        for name in names:
            v = fn.__globals__.get(name)
            if inspect.ismodule(v) and str(getattr(v, "__file__", "")).endswith(".py"):
                files.add(Path(v.__file__).resolve())
            elif inspect.isfunction(v) or hasattr(v, "py_func"):
                todo.append(v)
    return files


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
        n_params = sum(len(p) for _, _, _, p, _ in laws)
        n_rows = max(1, sum(r for *_, r in laws))
        self.P = np.zeros(P_COMMON + n_params + n_rows)
        self.I = np.zeros(N_I, np.int64)
        self.x, self.DX = np.zeros(n_x), np.zeros(n_x)
        self.F = np.zeros((n_rows, 4))
        self.held = np.zeros(N_PROBES + AMB_STATES)   # the digital controller's view at its last tick
        self.touchdown = np.zeros((2, 4))             # per backup bearing: (reached, t s, X m, Y m)
        self.record = np.zeros((1, 1))                # the record's channels (REC_FIXED, forces) by sample
        self.profile = np.zeros((7, 2))               # the speed profile's table (twin.core.profile)
        self.lag = np.zeros((N_PROBES, 2 + N_HISTORY))   # the derivative filters' lag and history (_filter_stage)
        self.lag_weights = np.zeros((4, N_HISTORY + 1))   # lag_weights(dt, tau_d)
        self.scratch = np.zeros((3, n_x))             # the rates of x, and x shifted along them
        calls, p0, r0 = [], P_COMMON, 0
        for k, (name, fn, phase, params, rows) in enumerate(laws):
            self.P[p0:p0 + len(params)] = params
            calls.append((f"law_{k}", phase, p0, p0 + len(params), r0, r0 + rows))
            p0, r0 = p0 + len(params), r0 + rows
        self._set_axes(laws, P_COMMON + n_params)
        self.source = compose(calls)
        self.I[I_NREADING] = sum(1 for _, _, phase, _, _ in laws if phase == 0)
        key = (self.source, tuple(fn for _, fn, *_ in laws), compiled)
        if key not in _COMPOSED:
            _COMPOSED[key] = _Composition(calls, [(name, fn) for name, fn, *_ in laws], compiled)
        self._composition = _COMPOSED[key]
        self.compiled = self._composition.compiled
        self.why_interpreted = self._composition.why_interpreted
        self.callback = self._composition.callback   # the numba cfunc (None: interpreted, or loaded natively)

    def _set_axes(self, laws, rows_at: int):
        """The radial bearings' axes from the law that sets them (``Effect.axes_at``: the AMB's),
        and each force row's frame (``Effect.actuator_frame``) as codes from P[rows_at] on."""
        P = self.P
        P[P_AXES], P[P_ROWS] = 0.0, rows_at
        P[P_CS1:P_CS1 + N_AXES - 1] = (1.0, 0.0) * ((N_AXES - 1) // 2)
        r0, setter = 0, None
        for name, _, _, params, rows in laws:
            cls = REGISTRY.get(name)
            if cls is not None and cls.axes_at is not None:
                P[P_AXES:P_AXES + N_AXES] = params[cls.axes_at:cls.axes_at + N_AXES]
                setter = cls
            if cls is not None and cls.actuator_frame:
                for r, plane in enumerate(cls.planes[:rows]):
                    if plane in BEARING_PLANES:
                        P[rows_at + r0 + r] = 1 + BEARING_PLANES.index(plane)
            r0 += rows
        turned = (P[P_CA1:P_CA1 + 4:2] != 1.0) | (P[P_CA1 + 1:P_CA1 + 4:2] != 0.0)   # the actuators' axes
        if P[P_AXES] == 0.0 or not turned.any():
            return
        for name, _, _, _, rows in laws:   # a controller's law that does not say its rows' frame
            cls = REGISTRY.get(name)
            if (cls is not None and rows and not cls.actuator_frame and setter is not None
                    and setter.name in cls.requires and set(cls.planes) & set(BEARING_PLANES)):
                warnings.warn(f"twin: effect {name!r} needs {setter.name!r} and writes forces at the bearings "
                              f"without saying their frame (Effect.actuator_frame); with the actuators turned "
                              f"they are taken along the machine's x and y")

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

    def set_filters(self, amb_offset: int, K_t: float, tau_d: float):
        """A continuous controller whose derivative filters the kernel integrates exactly: the
        AMB states at x[amb_offset:], sensor gain K_t V/m and derivative filter tau_d s."""
        self.I[I_FILTER], self.I[I_AMB] = 1, amb_offset
        self.P[P_KT], self.P[P_TAUD] = K_t, tau_d

    def set_digital(self, amb_offset: int, steps_per_tick: int, tick_s: float, K_t: float, tau_d: float):
        """A digital controller: the AMB states at x[amb_offset:], a tick every steps_per_tick
        steps (tick_s s), sensor gain K_t V/m and derivative filter tau_d s."""
        self.I[I_DIGITAL], self.I[I_AMB], self.I[I_TICK], self.I[I_FILTER] = 1, amb_offset, steps_per_tick, 0
        self.P[P_TICK], self.P[P_KT], self.P[P_TAUD] = tick_s, K_t, tau_d

    def load_profile(self, profile):
        """The speed profile the rotor follows (a twin.core.profile.SpeedProfile)."""
        self.profile, self.P[P_H] = profile.table()
        self.P[P_T0] = profile.t_start

    # a run --------------------------------------------------------------------------
    def start_run(self, record: np.ndarray, n_skip: int, n_samples: int, n_force_rows: int, dt: float):
        """Fresh counters, controller hold, filter history and touchdown watch for steps of dt s;
        the record goes to ``record`` from step n_skip on, n_samples samples with n_force_rows force rows."""
        self.record, self.held[:], self.touchdown[:], self.lag[:] = record, 0.0, 0.0, 0.0
        I = self.I
        I[I_SKIP], I[I_NREC], I[I_NROWS] = n_skip, n_samples, n_force_rows
        I[I_CALL] = I[I_IREC] = I[I_HELD] = I[I_PAST] = 0
        self.P[P_WORST], self.P[P_DT] = 0.0, dt
        if I[I_FILTER] == 1:
            self.lag_weights[:] = lag_weights(dt, float(self.P[P_TAUD]))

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
                return self._composition.c_callback
            warnings.warn("twin: unexpected mjData layout; the laws run interpreted (slow)")
            self.compiled, self.why_interpreted = False, "unexpected mjData layout"
        arrays = (self.x, self.F, self.DX, self.P, self.I, self.profile, self.held, self.record, self.touchdown,
                  self.lag, self.lag_weights, self.scratch)
        stage_fn = self._composition.python_stage()

        def callback(m, d):
            stage_fn(d.time, d.qpos, d.qvel, d.act, d.ctrl, d.xfrc_applied.reshape(-1), *arrays)
        return callback

    def _write_userdata(self, m, d):
        """userdata: 0-4 the sizes of qpos, qvel, act, ctrl and the bodies; then address (and
        size) of x 5-6, F 7-8, DX 9, P 10-11, I 12, profile 13-14, held 15, record 16-18,
        touchdown 19, lag 20, lag_weights 21, scratch 22 (read by _CALLBACK_SOURCE)."""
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
        u[20], u[21], u[22] = self.lag.ctypes.data, self.lag_weights.ctypes.data, self.scratch.ctypes.data


@functools.lru_cache(maxsize=32)
def lag_weights(h: float, tau: float) -> np.ndarray:
    """The derivative filters' weights for steps of h s and tau = tau_d s, (4, N_HISTORY + 1).

    C = -tau (dP - tau d2P + tau^2 d3P) is the lag y - u of the filter's output on its slow
    solution when u follows P, a cubic (dkP its k-th derivative; exact for a cubic). Row j
    gives C at t_n + s_j, s = (0, h/2, h, -h) in weights on the rates u that P goes through:
    for j = 0, 3 those of the last step starts t_n - i h (i < N_HISTORY), for j = 1, 2 the
    stage's own at t_n + s_j, then those of t_n, t_n - h, ... W[j, N_HISTORY] = exp(-|s_j|/tau),
    the decay of the rest of the lag."""
    r = tau / h                                     # in steps
    history = -np.arange(N_HISTORY, dtype=float)
    W = np.zeros((4, N_HISTORY + 1))
    for j, s in enumerate((0.0, 0.5, 1.0, -1.0)):
        nodes = np.concatenate([[s], history[:-1]]) if j in (1, 2) else history
        for i in range(N_HISTORY):
            others = np.delete(nodes, i)
            basis = np.poly1d(others, r=True) / np.prod(nodes[i] - others)   # Lagrange: 1 at node i
            W[j, i] = -r * (basis.deriv(1)(s) - r * basis.deriv(2)(s) + r * r * basis.deriv(3)(s))
        W[j, N_HISTORY] = math.exp(-abs(s) / r)
    W.setflags(write=False)
    return W


_C_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)   # MuJoCo's mjfGeneric


class _Composition:
    """The laws of one structure, bound into ``stage`` (and compiled into ``callback``),
    shared by every run with that structure: the numbers live in P, so a fit's trials
    compile nothing. A compiled composition whose laws are module-level functions is
    written to the cache folder and its callback kept by numba's cache and as machine code
    (twin.sim.native), which a new process links in ~0.02 s instead of compiling (~4 s) or
    loading through numba (~0.3 s). ``c_callback`` is what MuJoCo calls."""

    def __init__(self, calls, laws, compiled: bool = True):
        self._calls, self._laws = calls, laws
        self.stage = self.callback = self.c_callback = None
        self.why_interpreted = "" if compiled else "asked for (Options.compiled = False)"
        if not self.why_interpreted and not _numba_installed():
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
        self.python_stage()

    def python_stage(self):
        """``stage`` as Python calls it: numba's (compiled), or the laws interpreted."""
        if self.stage is None:
            ns = {f"law_{k}": fn for k, (_, fn) in enumerate(self._laws)}
            exec(compile(composition_source(self._calls, self._laws, False, None, False), "<twin laws>", "exec"), ns)
            self.stage = ns["stage"]
        return self.stage

    def _build(self, calls, laws, offsets):
        import importlib.util
        import sys

        where = cache_dir()
        cacheable = where is not None and all(_importable(fn) for _, fn in laws)
        src = composition_source(calls, laws, True, offsets, cacheable)
        if not cacheable:
            _numba()
            notice("compiling the model's laws (a few seconds; "
                   + ("no cache folder can be written" if where is None else "a law that is not a module's function "
                      "is compiled again in every process") + ")")
            ns = {f"law_{k}": fn for k, (_, fn) in enumerate(laws)}
            exec(compile(src, "<twin laws>", "exec"), ns)
            self.stage, self.callback = ns["stage"], ns["callback"]
            self.c_callback = self.callback.ctypes
            return
        import hashlib
        key = hashlib.sha1((src + _source_fingerprint(laws)).encode()).hexdigest()[:20]
        path, kept = where / f"laws_{key}.py", where / f"laws_{key}.native"
        with _one_at_a_time(where / f"laws_{key}.lock"):   # another process compiling it: wait, then link it
            address = native.load(kept) if kept.exists() else None
            if address is not None:
                self.c_callback = _C_CALLBACK(address)
                return
            if not path.exists():
                from twin.core.files import atomic_write_bytes
                atomic_write_bytes(path, src.encode())
            _numba()
            if not any((where / "__pycache__").glob(f"laws_{key}.*.nbi")):    # numba's own cache has it not
                notice(f"compiling the model's laws for these effects (once, a few seconds; kept in {where})")
            name = f"twin_laws_{key}"
            spec = importlib.util.spec_from_file_location(name, path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod
            spec.loader.exec_module(mod)
            self.stage, self.callback = mod.stage, mod.callback
            self.c_callback = self.callback.ctypes
            if not kept.exists():
                native.save(kept, self.callback)


@contextmanager
def _one_at_a_time(lock: Path):
    """An exclusive lock on a file for the block (POSIX; elsewhere none): processes that build
    the same composition at once (test workers, batch workers) compile it once."""
    try:
        import fcntl
        f = open(lock, "a")
    except (ImportError, OSError):
        yield
        return
    with f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _which_law_fails(laws) -> str:
    """Name the first law numba cannot compile (on scratch arrays), or ''."""
    for name, fn in laws:
        try:
            _jit(fn)(np.zeros(64), np.zeros(256), np.zeros((8, 4)), np.zeros(64))
        except Exception as e:
            return f"the law of {name!r} does not compile with numba ({type(e).__name__})"
    return ""


_COMPOSED: dict = {}
