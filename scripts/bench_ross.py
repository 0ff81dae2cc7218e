"""Benchmark: the peer, side by side in one run. The reference machine's rigid rotor on its
two non-collocated AMBs, 3 s of rotor time at 2000 rpm (the first critical speed, where the
response is most sensitive to the controller's derivative term) started centred at speed,
as the twin simulates it and as ROSS 3.1 (ross-rotordynamics, https://github.com/petrobras/ross)
integrates it in time; each run's 1X over the last second against the linear model's
harmonic steady state (|X - X_ss| / |X_ss|, worst of x1, y1, x2, y2), and each one's wall
time (median of ``--repeats``, the two in turn, each model built and its kernel or
controller set up before the clock starts), quiet and with one other core busy.

The rotor in ROSS: five nodes (the two probe planes, the two actuator planes, the centre
of gravity), a shaft 1000x as stiff as steel and nearly massless, the machine file's mass
and inertias as a disk at the centre of gravity; a ``MagneticBearingElement`` at each
actuator plane with its ``sensor_node`` at the probe plane, its gap, bias and pole area
chosen so that its ks and ki are the machine file's k_s and k_i, and the machine file's
PID (its sensor and amplifier gains folded into the gains, as ROSS's time domain uses
the controller alone); the unbalance of the machine file as forces at the probe planes.
ROSS's time-domain magnet force is ``ki * i + ks * x`` with its ks negative (a restoring
force), where its own frequency domain (and the physics) have the magnet's negative
stiffness ``ks + ki C`` (a force +|ks| x); the script corrects the time domain's sign
(``--as-ross-has-it`` leaves it, and the rotor is then over-stiff). ROSS integrates by
Newmark's method with a pseudo-modal reduction (``--modes``, its fastest set-up here) at
``--dt``: its error is first order in dt, and 1e-5 s brings it within 1% of the 1X.

ROSS 3.1 needs Python >= 3.13. Where it installs:

    python3.13 -m venv .venv-ross && . .venv-ross/bin/activate
    pip install -e . ross-rotordynamics==3.1.0
    python scripts/bench_ross.py [--dt 1e-5] [--repeats 3] [--modes 12]

Without ROSS it says so and measures the twin alone (exit status 2: no comparison made).
"""
import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_busy import load_line, quiet_and_busy  # noqa: E402
from twin.analysis import signals  # noqa: E402
from twin.core.machine import Machine  # noqa: E402
from twin.core.profile import SpeedProfile  # noqa: E402
from twin.effects import build_effects  # noqa: E402
from twin.linear.harmonic import unbalance_response  # noqa: E402
from twin.sim.engine import Options, Simulation  # noqa: E402

RPM, SECONDS = 2000.0, 3.0
MU0 = 4e-7 * np.pi
G_MM = 1e-6                  # kg m per g mm
ROSS_VERSION = "3.1"


def one_x_error(channels: dict, theta: np.ndarray, t: np.ndarray, reference: np.ndarray) -> float:
    """Worst relative 1X error over the last second, of x1, y1, x2, y2."""
    last = t >= SECONDS - 1.0
    X = np.array([signals.one_x(channels[c][last], theta[last]) for c in signals.CHANNELS])
    return float(np.max(np.abs(X - reference) / np.abs(reference)))


# the twin -------------------------------------------------------------------------


def twin_setup(machine):
    sim = Simulation(machine, [], Options(progress=False, fs=5000.0, record_forces=False))
    sim.run(SpeedProfile.constant(machine, RPM, 0.01), start="levitated")   # compile or load the kernel
    return sim


def twin_run(sim, machine, reference) -> tuple[float, float]:
    """(wall s, 1X error) of one 3 s run."""
    prof = SpeedProfile.constant(machine, RPM, SECONDS)
    t0 = time.perf_counter()
    res = sim.run(prof, start="levitated")
    wall = time.perf_counter() - t0
    return wall, one_x_error({c: res[c] for c in signals.CHANNELS}, res["theta"], res.t, reference)


# ROSS -------------------------------------------------------------------------------


def amb_constants(machine) -> tuple[float, float]:
    """(k_s, k_i) of the machine file: 4 G i0^2 / g0^3 and 4 G i0 / g0^2."""
    amb = machine["amb"]
    G, i0, g0 = amb["magnet_gain"], amb["bias_current"], amb["gap"]
    return 4 * G * i0 ** 2 / g0 ** 3, 4 * G * i0 / g0 ** 2


def ross_rotor(rs, machine, as_ross_has_it: bool = False):
    """The machine's rotor in ROSS, and the node of each probe plane (bearing 1's, 2's)."""
    geo, rotor, amb, ctl = machine["geometry"], machine["rotor"], machine["amb"], machine["controller"]
    z = sorted({geo["sensor1_z"], geo["bearing1_z"], 0.0, geo["bearing2_z"], geo["sensor2_z"]})
    node = {v: k for k, v in enumerate(z)}
    stiff = rs.Material(name="stiff_light", rho=7850.0 * 1e-6, E=1000 * 2.1e11, Poisson=0.3)
    shaft = [rs.ShaftElement(L=z[k + 1] - z[k], idl=0.0, odl=2 * rotor["radius"], material=stiff, n=k)
             for k in range(len(z) - 1)]
    disk = rs.DiskElement(n=node[0.0], m=rotor["mass"], Id=rotor["J_transverse"], Ip=rotor["J_polar"])
    k_s, k_i = amb_constants(machine)
    nw, g0, i0 = 200, amb["gap"], amb["bias_current"]
    ag = 4 * amb["magnet_gain"] / (MU0 * nw ** 2)        # ROSS's ks = -4 G i0^2/g0^3, ki = 4 G i0/g0^2 at alpha 0
    gain = ctl["amplifier_gain"] * ctl["gain"] * ctl["sensor_gain"]       # A per m of the sensor plane
    bearings = []
    for j in (1, 2):
        b = rs.MagneticBearingElement(
            n=node[geo[f"bearing{j}_z"]], g0=g0, i0=i0, ag=ag, nw=nw, alpha=0.0, k_amp=1.0, k_sense=1.0,
            kp_pid=gain, ki_pid=gain / ctl["reset_time"], kd_pid=gain * ctl["prediction_time"],
            n_f=1.0 / ctl["derivative_time_constant"], sensors_axis_rotation=0.0,
            sensor_node=node[geo[f"sensor{j}_z"]], tag=f"AMB {j}")
        if not (np.isclose(-b.ks, k_s, rtol=1e-9) and np.isclose(b.ki, k_i, rtol=1e-9)):
            raise SystemExit(f"ROSS's AMB constants ks {b.ks:.6g}, ki {b.ki:.6g} are not the machine file's "
                             f"-k_s {-k_s:.6g}, k_i {k_i:.6g}: its MagneticBearingElement has changed")
        if not as_ross_has_it:
            b.ks = -b.ks      # the magnet's negative stiffness: a force +k_s x, as ROSS's frequency domain has it
        bearings.append(b)
    model = rs.Rotor(shaft_elements=shaft, disk_elements=[disk], bearing_elements=bearings)
    return model, (node[geo["sensor1_z"]], node[geo["sensor2_z"]])


def unbalance_forces(machine, model, nodes, t) -> np.ndarray:
    """F_x + j F_y = omega^2 U e^{j omega t} at each unbalance plane (the probe planes), as the twin's law."""
    omega = RPM * np.pi / 30
    u, geo = machine["unbalance"], machine["geometry"]
    F = np.zeros((len(t), model.ndof))
    for j, n in zip((1, 2), nodes):
        if not np.isclose(u[f"plane{j}_z"], geo[f"sensor{j}_z"]):
            raise SystemExit(f"unbalance plane {j} is not at its probe plane: add a node for it")
        f = omega ** 2 * complex(*u[f"plane{j}_g_mm"]) * G_MM * np.exp(1j * omega * t)
        F[:, model.number_dof * n + 0], F[:, model.number_dof * n + 1] = f.real, f.imag
    return F


def ross_run(model, nodes, machine, reference, dt: float, modes: int) -> tuple[float, float]:
    """(wall s, 1X error) of one ROSS time response of 3 s at step dt."""
    t = np.arange(0.0, SECONDS + dt / 2, dt)
    F = unbalance_forces(machine, model, nodes, t)
    omega = RPM * np.pi / 30
    t0 = time.perf_counter()
    response = model.run_time_response(omega, F, t, method="newmark",
                                       model_reduction={"method": "pseudomodal", "num_modes": modes})
    wall = time.perf_counter() - t0
    y = response.yout
    nd = model.number_dof
    channels = {"x1": y[:, nd * nodes[0]], "y1": y[:, nd * nodes[0] + 1],
                "x2": y[:, nd * nodes[1]], "y2": y[:, nd * nodes[1] + 1]}
    return wall, one_x_error(channels, omega * t, t, reference)


def measure(sim, machine, reference, ross, repeats: int) -> dict[str, tuple[list[float], float]]:
    """Each one's wall times (s, ``repeats`` runs, the two in turn) and its last 1X error;
    ``ross``: (model, nodes, dt, modes), or None for the twin alone."""
    runs = {"twin": lambda: twin_run(sim, machine, reference)}
    if ross is not None:
        model, nodes, dt, modes = ross
        runs["ROSS"] = lambda: ross_run(model, nodes, machine, reference, dt, modes)
    walls, errors = {name: [] for name in runs}, {}
    for _ in range(repeats):
        for name, run in runs.items():
            wall, errors[name] = run()
            walls[name].append(wall)
    return {name: (walls[name], errors[name]) for name in runs}


def print_twin_alone(label: str, rows, repeats: int):
    walls, err = rows["twin"]
    print(f"{label}: the twin alone {statistics.median(walls):.3f} s (median of {repeats}, "
          f"{min(walls):.3f}-{max(walls):.3f}), 1X within {100 * err:.1e}%")


def print_side_by_side(label: str, rows, steps: dict[str, float]):
    print(f"{label}: {'':6s} {'step s':>8} {'1X error':>10} {'wall s (median)':>16} {'min-max':>14}")
    for name, (walls, err) in rows.items():
        print(f"{'':{len(label) + 2}s}{name:6s} {steps[name]:8.0e} {100 * err:9.1e}% "
              f"{statistics.median(walls):16.3f} {min(walls):6.3f}-{max(walls):.3f}")
    ross, twin = rows["ROSS"][0], rows["twin"][0]
    pairs = ", ".join(f"{r / w:.0f}" for r, w in zip(ross, twin))
    print(f"{'':{len(label) + 2}s}ROSS / twin = {statistics.median(ross) / statistics.median(twin):.0f}x "
          f"(run by run {pairs}); goal >= 100x at a 1X within 1% for both")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dt", type=float, default=1e-5, help="ROSS's time step, s (default 1e-5)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--modes", type=int, default=12, help="modes ROSS's pseudo-modal reduction keeps")
    ap.add_argument("--as-ross-has-it", action="store_true", help="leave ROSS's time-domain ks sign as it is")
    a = ap.parse_args()
    machine = Machine.reference()
    reference = unbalance_response(machine, build_effects(machine, []), RPM)
    sim = twin_setup(machine)
    have_ross = importlib.util.find_spec("ross") is not None
    print(load_line())
    print(f"{SECONDS:g} s of rotor time at {RPM:g} rpm, started centred; 1X over the last second against the "
          f"harmonic steady state (worst of x1, y1, x2, y2); Python {sys.version.split()[0]}")
    if not have_ross:
        print(f"ROSS is not installed here: no comparison made. It installs with "
              f"'pip install ross-rotordynamics=={ROSS_VERSION}.0', which needs Python >= 3.13 "
              f"(this is {sys.version.split()[0]}).")
        quiet, busy = quiet_and_busy(lambda: measure(sim, machine, reference, None, a.repeats))
        print_twin_alone("quiet", quiet, a.repeats)
        print_twin_alone("one other core busy", busy, a.repeats)
        return 2
    import ross as rs

    model, nodes = ross_rotor(rs, machine, a.as_ross_has_it)
    print(f"ROSS {rs.__version__}: {model.ndof} DOF, Newmark with a pseudo-modal reduction to "
          f"{a.modes} modes" + ("; its time-domain ks sign as ROSS has it" if a.as_ross_has_it else
                                "; its time-domain ks sign corrected"))
    ross = (model, nodes, a.dt, a.modes)
    quiet, busy = quiet_and_busy(lambda: measure(sim, machine, reference, ross, a.repeats))
    steps = {"twin": sim.model.opt.timestep, "ROSS": a.dt}
    print_side_by_side("quiet", quiet, steps)
    print_side_by_side("one other core busy", busy, steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
