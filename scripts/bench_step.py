"""Benchmark: the twin's cost per step against a bare RK4 ``mj_step`` of the same model,
measured side by side in one process, quiet and again with one other core busy.
Goal: ratio <= 1.3 with all effects on.

All effects on: amb, unbalance, ump, anisotropy and touchdown (the backup rings' geometry
in the model). Three comparisons, each the best of interleaved repeats (so a noisy
neighbour affects both sides):
- ``run``: a whole ``Simulation.run`` (set-up, steady start, the record, Python's checks
  between chunks) per step, against bare steps with the same flags (contact detection off
  while the rotor is far from the rings, as the engine keeps it);
- ``contact on``: the twin's callback with contact detection forced on in both;
- without a touchdown study (no ring geometry): amb, unbalance, ump, anisotropy.

    python scripts/bench_step.py [--seconds 2] [--repeats 7]
"""
import argparse
import time

import mujoco

from bench_busy import load_line, quiet_and_busy
from twin.sim import kernel as K
from twin.sim.engine import Options, Simulation
from twin.core.machine import Machine
from twin.core.profile import SpeedProfile


def bare(sim, n, contact):
    """Seconds per step of plain mj_step, no callback: the rotor centred and spinning, and
    gravity off so that, unsupported, it stays centred as the levitated one does."""
    m, d = sim.model, sim.data
    mujoco.set_mjcb_control(None)
    _contact(m, contact)
    g = m.opt.gravity.copy()
    m.opt.gravity[:] = 0.0
    mujoco.mj_resetData(m, d)
    d.qpos[sim.qadr + 3] = 1.0
    d.qvel[sim.vadr + 5] = 2000 * 3.141592653589793 / 30
    try:
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, n)
        return (time.perf_counter() - t0) / n
    finally:
        m.opt.gravity[:] = g
        _contact(m, False)


def twin_run(sim, prof, n):
    t0 = time.perf_counter()
    sim.run(prof)
    return (time.perf_counter() - t0) / n


def twin_callback(sim, n):
    """Seconds per step of mj_step with the twin's compiled callback and contact on."""
    m, d = sim.model, sim.data
    sim.run(SpeedProfile.constant(sim.machine, 2000.0, 0.01))     # a steady, levitated state
    kern = sim.kernel
    kern.I[K.I_CALL], kern.I[K.I_RUN] = 0, 1    # count stages as in a run (the record is full)
    mujoco.set_mjcb_control(kern.install(m, d))
    _contact(m, True)
    try:
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, n)
        return (time.perf_counter() - t0) / n
    finally:
        kern.I[K.I_RUN] = 0
        mujoco.set_mjcb_control(None)
        _contact(m, False)


def _contact(m, on):
    bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m.opt.disableflags = (m.opt.disableflags & ~bit) if on else (m.opt.disableflags | bit)


def measure(sim, seconds, repeats, contact_too):
    """us per step: best of interleaved repeats of each side."""
    prof = SpeedProfile.constant(sim.machine, 2000.0, seconds)
    n = int(round(seconds / sim.model.opt.timestep))
    best = {"bare": [], "run": [], "bare contact": [], "callback contact": []}
    for _ in range(repeats):
        best["bare"].append(bare(sim, n, contact=False))
        best["run"].append(twin_run(sim, prof, n))
        if contact_too:
            best["bare contact"].append(bare(sim, n // 5, contact=True))
            best["callback contact"].append(twin_callback(sim, n // 5))
    return {k: min(v) * 1e6 for k, v in best.items() if v}


def report(title, p, b):
    print(title)
    print(f"  without a touchdown study (amb, unbalance, ump, anisotropy; no ring geometry):")
    print(f"    bare mj_step {p['bare']:6.2f} us, twin run {p['run']:6.2f} us per step, ratio {p['run'] / p['bare']:.2f}")
    print(f"  all effects on (the same and touchdown, ring geometry):")
    print(f"    bare mj_step {b['bare']:6.2f} us, twin run {b['run']:6.2f} us per step, ratio {b['run'] / b['bare']:.2f}"
          f"   (goal <= 1.3)")
    print(f"    contact on in both: bare {b['bare contact']:6.2f} us, twin callback {b['callback contact']:6.2f} us, "
          f"ratio {b['callback contact'] / b['bare contact']:.2f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated time per repeat, s")
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    print(load_line())
    machine = Machine.reference()
    plain = Simulation(machine, ["ump", "anisotropy"], Options(progress=False))
    full = Simulation(machine, ["ump", "anisotropy", "touchdown"], Options(progress=False))
    t0 = time.perf_counter()
    for sim in (plain, full):
        sim.run(SpeedProfile.constant(machine, 2000.0, 0.01))    # compile or load (first run in this process)
    t_first = time.perf_counter() - t0
    print(f"RK4, dt = {full.model.opt.timestep:g} s; compiled: {full.kernel.compiled}; first runs in this process "
          f"(compile, or load the kept callbacks): {t_first:.2f} s")
    (p, b), (pb, bb) = quiet_and_busy(lambda: (measure(plain, a.seconds, a.repeats, False),
                                               measure(full, a.seconds, a.repeats, True)))
    report("quiet:", p, b)
    report("with one other core busy:", pb, bb)
    print(f"wall time per simulated second, all effects on: {b['run'] * 1e-6 / full.model.opt.timestep:.3f} s quiet, "
          f"{bb['run'] * 1e-6 / full.model.opt.timestep:.3f} s busy")


if __name__ == "__main__":
    main()
