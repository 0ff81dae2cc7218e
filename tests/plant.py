"""An independent plant for test records: the linearised rigid rotor on its two PID
bearings, written from docs/physics.md and the machine file alone, with none of twin's code.

Records made here break the twin's own assumptions where a test asks (a wandering
speed, another balance state, runout, coloured noise), and they do not come out of
the fitting path that the diagnosis uses, so a diagnosis that merely agrees with
itself cannot pass. Integration: fixed-step RK4 of the 16 states (q, q', I, w),
q = (x, y, p_x, p_y) at the centre of gravity, compiled with numba.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numba
import numpy as np

REFERENCE = Path(__file__).resolve().parents[1] / "twin" / "data" / "reference.toml"


def machine_values(path=REFERENCE) -> dict:
    return tomllib.loads(Path(path).read_text())


MU0 = 4e-7 * math.pi      # vacuum permeability, H/m


def pull_stiffness(m=None) -> float:
    """The motor's pull stiffness k_m, N/m, from the machine file's motor data alone:
    M0 = 3 N I_m K_pd / pi, k_m = rho mu0 pi R M0^2 l_m / (2 c^3) (paper eq11, R the
    rotor radius; docs/physics.md). The twin's own Machine.k_m is not used, so an error
    there does not cancel out of the pull tests."""
    mo = (m or machine_values())["motor"]
    M0 = 3 * mo["series_turns_per_phase"] * mo["magnetizing_current_peak"] * mo["winding_factor"] / math.pi
    R = mo["rotor_diameter"] / 2
    return mo["flux_ratio"] * MU0 * math.pi * R * M0 ** 2 * mo["length"] / (2 * mo["air_gap"] ** 3)


def slip_at(rpm, m=None):
    """The slip frequency, Hz, at shaft speed(s) ``rpm`` from the machine file's slip table
    alone: the mid value (min + max) / 2 interpolated linearly in speed, and beyond the
    table's ends the end row's times (n / n_end)^2 (windage drag, slip proportional to
    torque; docs/physics.md)."""
    table = (m or machine_values())["slip"]
    n = np.asarray(table["speed_rpm"], float)
    mid = 0.5 * (np.asarray(table["min_hz"], float) + np.asarray(table["max_hz"], float))
    r = np.abs(np.asarray(rpm, float))
    out = np.where(r < n[0], mid[0] * (r / n[0]) ** 2,
                   np.where(r > n[-1], mid[-1] * (r / n[-1]) ** 2, np.interp(r, n, mid)))
    return float(out) if np.ndim(out) == 0 else out


K_M = pull_stiffness()


def process_forces(rng, fs, duration, rms_n, band_hz=(5.0, 300.0), settle=3.0):
    """Broadband random forces at the two bearings (4, ...) N on (b1x, b1y, b2x, b2y), as a
    turbulent process or a drive's torque ripple puts on a rotor: white within ``band_hz``,
    each of RMS ``rms_n``, as a callable of time from -settle on (linear interpolation of a
    sequence at 4 fs) that ``record``'s ``forces`` takes."""
    rate = 4 * fs
    n = int(round((duration + settle + 1.0) * rate))
    spectrum = np.fft.rfft(rng.normal(size=(4, n)), axis=1)
    f = np.fft.rfftfreq(n, 1 / rate)
    spectrum[:, (f < band_hz[0]) | (f > band_hz[1])] = 0
    sequence = np.fft.irfft(spectrum, n, axis=1)
    sequence *= rms_n / sequence.std(axis=1, keepdims=True)
    grid = -settle + np.arange(n) / rate
    return lambda t: np.array([np.interp(t, grid, row) for row in sequence])


@numba.njit(cache=True)
def _rate(s, th, wr, al, extra, force, p, ds):
    """ds/dt. p: z_b1 z_b2 z_s1 z_s2 z_m, k_s k_i, K_x1 K_y1 K_x2 K_y2, K_t 1/T_i T_d tau_d,
    m J_t J_p, (z, Re U, Im U) x 2, k_pull, field angle, slip angle rate (rad/s), Re g, Im g
    (the pull's factor: the force k (u . d) u turned and scaled by g), then per axis a the
    unit vector its probe reads along (2) and the one its coil pair pushes along (2); then
    a cross-coupled stiffness at the motor plane, N/m.
    force: the process forces at the bearings (b1x, b1y, b2x, b2y), N, in the machine's frame."""
    zb, zs = (p[0], p[1]), (p[2], p[3])
    k_s, k_i, K_t, inv_ti, t_d, tau_d = p[5], p[6], p[11], p[12], p[13], p[14]
    m, J_t, J_p = p[15], p[16], p[17]
    Q = np.zeros(4)
    for a in range(4):
        j = a // 2                            # bearing / sensor plane
        ux, uy, vx, vy = p[29 + 4 * a], p[30 + 4 * a], p[31 + 4 * a], p[32 + 4 * a]
        e = K_t * (ux * (s[0] + zs[j] * s[2]) + uy * (s[1] + zs[j] * s[3]) + extra[a])
        i_c = -p[7 + a] * (e + s[8 + a] * inv_ti + t_d * (e - s[12 + a]) / tau_d)
        F = k_s * (vx * (s[0] + zb[j] * s[2]) + vy * (s[1] + zb[j] * s[3])) + k_i * i_c   # along v
        Q[0] += F * vx
        Q[1] += F * vy
        Q[2] += zb[j] * F * vx
        Q[3] += zb[j] * F * vy
        ds[8 + a] = e
        ds[12 + a] = (e - s[12 + a]) / tau_d
    for j in range(2):
        Q[0] += force[2 * j]
        Q[1] += force[2 * j + 1]
        Q[2] += zb[j] * force[2 * j]
        Q[3] += zb[j] * force[2 * j + 1]
    k_xy, z_m = p[45], p[4]
    if k_xy != 0.0:                           # a cross-coupled stiffness at the motor: F = k_xy (Y, -X)
        X_m, Y_m = s[0] + z_m * s[2], s[1] + z_m * s[3]
        Q[0] += k_xy * Y_m
        Q[1] -= k_xy * X_m
        Q[2] += z_m * k_xy * Y_m
        Q[3] -= z_m * k_xy * X_m
    cs, sn = math.cos(th), math.sin(th)
    for j in range(2):
        z, ur, ui = p[18 + 3 * j], p[19 + 3 * j], p[20 + 3 * j]
        a_r, a_i = ur * cs - ui * sn, ur * sn + ui * cs          # U e^{j theta}
        fx, fy = wr * wr * a_r + al * a_i, wr * wr * a_i - al * a_r   # (omega^2 - j alpha) U e^{j theta}
        Q[0] += fx
        Q[1] += fy
        Q[2] += z * fx
        Q[3] += z * fy
    return Q


@numba.njit(cache=True)
def _integrate(grid_t, theta, omega, alpha, extra, force, p, every, settle_steps):
    """RK4 on a grid of half steps; returns the readings at every ``every``-th full step
    after the first ``settle_steps`` steps."""
    n_steps = (len(grid_t) - 1) // 2
    s = np.zeros(16)
    ds = np.zeros(16)
    k = np.zeros((4, 16))
    n_out = (n_steps - settle_steps) // every + 1
    out = np.zeros((4, n_out))
    zs = (p[2], p[3])
    m, J_t, J_p, z_m, k_pull = p[15], p[16], p[17], p[4], p[24]
    for i in range(n_steps + 1):
        if i >= settle_steps and (i - settle_steps) % every == 0:
            col = (i - settle_steps) // every
            for a in range(4):
                ux, uy = p[29 + 4 * a], p[30 + 4 * a]
                out[a, col] = (ux * (s[0] + zs[a // 2] * s[2]) + uy * (s[1] + zs[a // 2] * s[3])
                               + extra[a, 2 * i])
        if i == n_steps:
            break
        h = grid_t[2 * i + 2] - grid_t[2 * i]
        for stage in range(4):
            g = 2 * i + (0 if stage == 0 else (1 if stage < 3 else 2))
            x = s.copy()
            if stage > 0:
                x += (h / 2 if stage < 3 else h) * k[stage - 1]
            Q = _rate(x, theta[g], omega[g], alpha[g], extra[:, g], force[:, g], p, ds)
            if k_pull != 0.0:
                th_s = p[25] + theta[g] + p[26] * grid_t[g]
                ux, uy = math.cos(th_s), math.sin(th_s)
                d = ux * (x[0] + z_m * x[2]) + uy * (x[1] + z_m * x[3])
                gr, gi = p[27], p[28]
                for c, u in ((0, ux * gr - uy * gi), (1, uy * gr + ux * gi)):   # g (u_x + j u_y)
                    Q[c] += k_pull * d * u
                    Q[2 + c] += z_m * k_pull * d * u
            wr = omega[g]
            ds[0:4] = x[4:8]
            ds[4] = Q[0] / m
            ds[5] = Q[1] / m
            ds[6] = (Q[2] - J_p * wr * x[7]) / J_t
            ds[7] = (Q[3] + J_p * wr * x[6]) / J_t
            k[stage] = ds
        s = s + h / 6 * (k[0] + 2 * k[1] + 2 * k[2] + k[3])
    return out


def record(fs, duration, theta, omega, alpha, *, m=None, unbalance_scale=1.0, k_pull=0.0, field_angle=0.0,
           slip_hz=0.0, pull_factor=1.0, gain_factors=(1, 1, 1, 1), runout=None, substeps=4, settle=3.0,
           sensor_deg=(0.0, 0.0), actuator_deg=(0.0, 0.0), forces=None, cross_stiffness=0.0):
    """Probe readings (4, N), m, sampled at fs (Hz) over [0, duration) s, for a rotor angle
    theta(t) (rad), speed omega(t) (rad/s) and acceleration alpha(t) (rad/s^2), vectorised
    callables valid from -settle on. k_pull: pull stiffness, N/m (k_m times the scale), its
    axis at field_angle + theta + pi slip_hz t; pull_factor (complex) turns and scales its
    force (rotor-cage currents: 1/(1 + j 2 pi f_slip tau_r)). runout(theta) -> (4, len)
    additions to the readings, m. ``substeps`` RK4 steps per sample. sensor_deg, actuator_deg:
    per bearing, the angle (degrees, from x towards y) of the direction its x probe reads and
    its x coil pair pushes along; y probe and y coils 90 degrees further. The readings are
    then the probes' (x1 along bearing 1's x probe, ...), and the runout adds to them.
    forces(t) -> (4, len): process forces at the bearings (b1x, b1y, b2x, b2y), N
    (``process_forces``). cross_stiffness: a cross-coupled stiffness k_xy at the motor plane,
    N/m (F_x = k_xy Y, F_y = -k_xy X: a seal's or the air gap's tangential force, outside
    the twin's catalogue)."""
    m = m or machine_values()
    r, g, a, c = m["rotor"], m["geometry"], m["amb"], m["controller"]
    k_s = 4 * a["magnet_gain"] * a["bias_current"] ** 2 / a["gap"] ** 3
    k_i = 4 * a["magnet_gain"] * a["bias_current"] / a["gap"] ** 2
    u = m["unbalance"]
    U1 = complex(*u["plane1_g_mm"]) * 1e-6 * unbalance_scale
    U2 = complex(*u["plane2_g_mm"]) * 1e-6 * unbalance_scale
    p = np.array([g["bearing1_z"], g["bearing2_z"], g["sensor1_z"], g["sensor2_z"], g["motor_z"], k_s, k_i,
                  *(c["amplifier_gain"] * c["gain"] * np.asarray(gain_factors, float)),
                  c["sensor_gain"], 1 / c["reset_time"], c["prediction_time"], c["derivative_time_constant"],
                  r["mass"], r["J_transverse"], r["J_polar"], u["plane1_z"], U1.real, U1.imag,
                  u["plane2_z"], U2.real, U2.imag, k_pull, field_angle, math.pi * slip_hz,
                  complex(pull_factor).real, complex(pull_factor).imag,
                  *_directions(sensor_deg, actuator_deg), cross_stiffness])
    h = 1.0 / (fs * substeps)
    settle_steps = int(round(settle / h))
    n = int(round(duration * fs))
    steps = settle_steps + (n - 1) * substeps
    grid_t = -settle_steps * h + h / 2 * np.arange(2 * steps + 1)
    th = theta(grid_t)
    extra = np.zeros((4, len(grid_t))) if runout is None else np.asarray(runout(th), float)
    force = np.zeros((4, len(grid_t))) if forces is None else np.ascontiguousarray(forces(grid_t), float)
    return _integrate(grid_t, th, omega(grid_t), alpha(grid_t), extra, force, p, substeps, settle_steps)


def _directions(sensor_deg, actuator_deg) -> list[float]:
    """Per axis x1, y1, x2, y2: the unit vector of its probe, then of its coil pair (an x
    direction (cos, sin), its y a quarter turn further, (-sin, cos))."""
    out = []
    for j in range(2):
        (cs, ss), (ca, sa) = [(math.cos(math.radians(d)), math.sin(math.radians(d)))
                              for d in (sensor_deg[j], actuator_deg[j])]
        out += [cs, ss, ca, sa, -ss, cs, -sa, ca]
    return out


def keyphasor(theta_samples: np.ndarray) -> np.ndarray:
    """1 on the first sample at or after each pass of theta through a multiple of 2 pi."""
    rev = np.floor(theta_samples / (2 * np.pi))
    kp = np.zeros(len(rev), dtype=int)
    kp[1:] = rev[1:] > rev[:-1]
    return kp


def write_csv(path, t, readings, speed_rpm, slip_hz, kp) -> None:
    """A measurement file (docs/measurement-format.md)."""
    table = np.column_stack([t - t[0], readings.T, speed_rpm, slip_hz])
    lines = ["t,x1,y1,x2,y2,speed_rpm,slip_hz,keyphasor"]
    lines += [f"{r[0]:.6f},{r[1]:.6e},{r[2]:.6e},{r[3]:.6e},{r[4]:.6e},{r[5]:.3f},{r[6]:.4f},{int(k)}"
              for r, k in zip(table.tolist(), kp)]
    Path(path).write_text("\n".join(lines) + "\n")


# --- injection records: the loop with an amplifier, a delay and a test signal ---------------
@numba.njit(cache=True)
def _loop_rates(s, v, a_inj, command_delayed, p, ds):
    """ds/dt of (q, q', I, w, i_coil) and the commands (4) of this state. p: z_b1 z_b2 z_s1
    z_s2, k_s k_i, K_x1 K_y1 K_x2 K_y2 (K_a K_c per axis), K_t 1/T_i T_d tau_d, m J_t J_p,
    omega_a (0: ideal amplifier), omega (spin, rad/s). v: the signals at the controller's
    input, V; a_inj: the currents added at the coils, A; command_delayed: the commands the
    coils follow now (the delay's output; NaN: the commands of this state)."""
    zb, zs = (p[0], p[1]), (p[2], p[3])
    k_s, k_i, K_t, inv_ti, t_d, tau_d = p[4], p[5], p[10], p[11], p[12], p[13]
    m, J_t, J_p, w_a, spin = p[14], p[15], p[16], p[17], p[18]
    commands = np.zeros(4)
    Q = np.zeros(4)
    for a in range(4):
        j, along = a // 2, a % 2
        e = K_t * (s[along] + zs[j] * s[2 + along]) + v[a]
        commands[a] = -p[6 + a] * (e + s[8 + a] * inv_ti + t_d * (e - s[12 + a]) / tau_d)
        ds[8 + a] = e
        ds[12 + a] = (e - s[12 + a]) / tau_d
    for a in range(4):
        j, along = a // 2, a % 2
        wanted = commands[a] if math.isnan(command_delayed[a]) else command_delayed[a]
        if w_a > 0.0:
            ds[16 + a] = w_a * (wanted - s[16 + a])
            coil = s[16 + a]
        else:
            ds[16 + a] = 0.0
            coil = wanted
        F = k_s * (s[along] + zb[j] * s[2 + along]) + k_i * (coil + a_inj[a])
        Q[along] += F
        Q[2 + along] += zb[j] * F
    ds[0:4] = s[4:8]
    ds[4] = Q[0] / m
    ds[5] = Q[1] / m
    ds[6] = (Q[2] - J_p * spin * s[7]) / J_t
    ds[7] = (Q[3] + J_p * spin * s[6]) / J_t
    return commands


@numba.njit(cache=True)
def _loop_integrate(n_steps, v_grid, a_grid, p, delay_steps, every, settle_steps):
    """RK4 of the loop on a grid of half steps (v_grid, a_grid: (4, 2 n_steps + 1)); the
    coils follow the commands delay_steps full steps late (0: none; >= 3), the command at
    a half step taken by cubic interpolation of the full steps'. Returns (probes m, coil
    currents A) at every ``every``-th step after ``settle_steps``."""
    s = np.zeros(20)
    ds = np.zeros(20)
    k = np.zeros((4, 20))
    history = np.zeros((4, n_steps + 1))     # the commands at the full steps
    n_out = (n_steps - settle_steps) // every + 1
    probes, currents = np.zeros((4, n_out)), np.zeros((4, n_out))
    late = np.full(4, np.nan)
    zs = (p[2], p[3])
    for i in range(n_steps + 1):
        for stage in range(4):
            g = 2 * i + (0 if stage == 0 else (1 if stage < 3 else 2))
            x = s.copy()
            if stage > 0:
                x += (0.5 if stage < 3 else 1.0) * k[stage - 1]
            if delay_steps > 0:
                half = g - 2 * delay_steps        # the half-step index the coils see now
                for a in range(4):
                    if half < 0:
                        late[a] = 0.0
                    elif half % 2 == 0:
                        late[a] = history[a, half // 2]
                    else:
                        c = half // 2
                        lo, hi = max(c - 1, 0), c + 2
                        late[a] = (-history[a, lo] + 9 * history[a, c] + 9 * history[a, c + 1] - history[a, hi]) / 16
            commands = _loop_rates(x, v_grid[:, g], a_grid[:, g], late, p, ds)
            if stage == 0:
                for a in range(4):
                    history[a, i] = commands[a]
                if i >= settle_steps and (i - settle_steps) % every == 0:
                    col = (i - settle_steps) // every
                    for a in range(4):
                        probes[a, col] = s[a % 2] + zs[a // 2] * s[2 + a % 2]
                        wanted = commands[a] if delay_steps == 0 else late[a]
                        currents[a, col] = (s[16 + a] if p[17] > 0.0 else wanted) + a_grid[a, g]
                if i == n_steps:
                    break
            k[stage] = ds * p[19]      # p[19]: the step h
        if i == n_steps:
            break
        s = s + (k[0] + 2 * k[1] + 2 * k[2] + k[3]) / 6
    return probes, currents


def multisine(lines_hz, rms, rng):
    """A multisine's lines: (frequencies Hz, 0-pk amplitudes, random phases), equal amplitudes
    of total RMS ``rms``."""
    lines = np.asarray(lines_hz, float)
    return lines, np.full(len(lines), rms * math.sqrt(2.0 / len(lines))), rng.uniform(0, 2 * math.pi, len(lines))


def injection_record(fs, duration, signals, *, m=None, rpm=0.0, k_s_scale=1.0, amplifier_hz=0.0, delay_s=0.0,
                     substeps=8, settle=3.0, noise_v=0.0, noise_a=0.0, rng=None):
    """An injection record of the loop, written from docs/physics.md and the machine file
    alone. ``signals``: {(axis 0-3, "v" or "a"): (lines Hz, amplitudes, phases)}, each a sum
    of cosines added to that axis' sensor signal at the controller's input (V) or to its
    coils' current (A). The plant: the rigid rotor at ``rpm`` (its gyroscopic coupling; no
    unbalance), k_s times ``k_s_scale``, a first-order current amplifier of ``amplifier_hz``
    (0: ideal), the coils following the commands ``delay_s`` late (a whole number of RK4
    steps, at least 3; 0: none). Returns (t, probes m (4, N), coil currents A (4, N),
    {column: signal (N)}), with white noise of RMS noise_v / K_t on the probes and noise_a
    on the currents."""
    m = m or machine_values()
    r, g, amb, c = m["rotor"], m["geometry"], m["amb"], m["controller"]
    k_s = k_s_scale * 4 * amb["magnet_gain"] * amb["bias_current"] ** 2 / amb["gap"] ** 3
    k_i = 4 * amb["magnet_gain"] * amb["bias_current"] / amb["gap"] ** 2
    h = 1.0 / (fs * substeps)
    delay_steps = int(round(delay_s / h))
    if delay_s and (delay_steps < 3 or abs(delay_steps * h - delay_s) > 1e-9 * delay_s):
        raise ValueError(f"the delay {delay_s:g} s must be a whole number (>= 3) of steps of {h:g} s")
    p = np.array([g["bearing1_z"], g["bearing2_z"], g["sensor1_z"], g["sensor2_z"], k_s, k_i,
                  *([c["amplifier_gain"] * c["gain"]] * 4), c["sensor_gain"], 1 / c["reset_time"],
                  c["prediction_time"], c["derivative_time_constant"], r["mass"], r["J_transverse"], r["J_polar"],
                  2 * math.pi * amplifier_hz, rpm * math.pi / 30, h])
    settle_steps = int(round(settle / h))
    n = int(round(duration * fs))
    n_steps = settle_steps + (n - 1) * substeps
    grid_t = -settle_steps * h + h / 2 * np.arange(2 * n_steps + 1)
    v_grid, a_grid = np.zeros((4, len(grid_t))), np.zeros((4, len(grid_t)))
    columns = {}
    t = np.arange(n) / fs
    names = ("b1x", "b1y", "b2x", "b2y")
    for (axis, at), (f, amp, phase) in signals.items():
        def value(tt):
            return np.sum(amp[:, None] * np.cos(2 * math.pi * np.outer(f, tt) + phase[:, None]), axis=0)
        (v_grid if at == "v" else a_grid)[axis] = value(grid_t)
        columns[f"inj_{names[axis]}_{at}"] = value(t)
    probes, currents = _loop_integrate(n_steps, v_grid, a_grid, p, delay_steps, substeps, settle_steps)
    rng = rng or np.random.default_rng(0)
    if noise_v:
        probes = probes + rng.normal(0, noise_v / c["sensor_gain"], probes.shape)
    if noise_a:
        currents = currents + rng.normal(0, noise_a, currents.shape)
    return t, probes, currents, columns


def write_injection_csv(path, t, probes, currents, columns, rpm=0.0) -> None:
    """An injection record as a measurement file (docs/measurement-format.md): the format's
    columns (no keyphasor; the speed constant), the coil currents and the injections."""
    names = ["t", "x1", "y1", "x2", "y2", "speed_rpm", "i_b1x", "i_b1y", "i_b2x", "i_b2y", *columns]
    table = np.column_stack([t, probes.T, np.full(len(t), rpm), currents.T, *[columns[k] for k in columns]])
    lines = [",".join(names)] + [",".join(f"{v:.9e}" for v in row) for row in table.tolist()]
    Path(path).write_text("\n".join(lines) + "\n")
