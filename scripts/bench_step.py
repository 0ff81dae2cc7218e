"""Benchmark: the twin's cost per step against a bare ``mj_step`` of the same model and
integrator (RK4), measured side by side in one process. Goal: ratio <= 2.0.

Effects on: amb, unbalance, ump, anisotropy and touchdown. Two comparisons:
- ``run``: a whole ``Simulation.run`` (set-up, steady start, the record, Python's checks
  between chunks) per step, against bare steps with the same flags (contact off while
  the rotor is far from the rings, as the engine keeps it);
- ``contact on``: the twin's callback with contact detection forced on in both.
Timings are the best of interleaved repeats, so a noisy neighbour affects both sides.

    python scripts/bench_step.py [--seconds 2] [--repeats 5]
"""
import argparse
import time

import mujoco
import numpy as np

from twin.sim import kernel as K
from twin.sim.engine import Options, Simulation
from twin.core.machine import Machine
from twin.core.profile import SpeedProfile

EFFECTS = ["ump", "anisotropy", "touchdown"]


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
    d.qvel[sim.vadr + 5] = 2000 * np.pi / 30
    try:
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, n)
        return (time.perf_counter() - t0) / n
    finally:
        m.opt.gravity[:] = g


def twin_run(sim, prof, n):
    t0 = time.perf_counter()
    sim.run(prof)
    return (time.perf_counter() - t0) / n


def twin_callback(sim, prof, n):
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


def _contact(m, on):
    bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m.opt.disableflags = (m.opt.disableflags & ~bit) if on else (m.opt.disableflags | bit)


def measure(machine, effects, seconds, repeats, contact_too):
    sim = Simulation(machine, effects, Options(progress=False))
    prof = SpeedProfile.constant(machine, 2000.0, seconds)
    n = int(round(seconds / sim.model.opt.timestep))
    t0 = time.perf_counter()
    sim.run(SpeedProfile.constant(machine, 2000.0, 0.01))    # compile or load (first run in this process)
    t_first = time.perf_counter() - t0
    best = {"bare": [], "run": [], "bare contact": [], "callback contact": []}
    for _ in range(repeats):
        best["bare"].append(bare(sim, n, contact=False))
        best["run"].append(twin_run(sim, prof, n))
        if contact_too:
            best["bare contact"].append(bare(sim, n, contact=True))
            best["callback contact"].append(twin_callback(sim, prof, n))
    return sim, t_first, {k: min(v) * 1e6 for k, v in best.items() if v}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated time per repeat, s")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    machine = Machine.reference()
    plain_sim, t_first, p = measure(machine, ["ump", "anisotropy"], a.seconds, a.repeats, contact_too=False)
    sim, _, b = measure(machine, EFFECTS, a.seconds, a.repeats, contact_too=True)
    print(f"RK4, dt = {sim.model.opt.timestep:g} s; compiled: {sim.kernel.compiled}; first run in this "
          f"process (compiles, or loads the cached callback): {t_first:.2f} s")
    print(f"amb, unbalance, ump, anisotropy (no backup-ring geometry, {plain_sim.model.ngeom} geoms):")
    print(f"  bare mj_step:                              {p['bare']:6.2f} us/step")
    print(f"  twin Simulation.run (steady start, record): {p['run']:6.2f} us/step   ratio {p['run'] / p['bare']:.2f}")
    print(f"  wall time per simulated second:            {p['run'] * 1e-6 / sim.model.opt.timestep:.3f} s")
    print(f"all effects on: amb, unbalance, {', '.join(EFFECTS)} ({sim.model.ngeom} geoms):")
    print(f"  bare mj_step, contact off:                 {b['bare']:6.2f} us/step")
    print(f"  twin Simulation.run (steady start, record): {b['run']:6.2f} us/step")
    print(f"  bare mj_step, contact on:                  {b['bare contact']:6.2f} us/step")
    print(f"  mj_step + twin callback, contact on:       {b['callback contact']:6.2f} us/step   "
          f"ratio {b['callback contact'] / b['bare contact']:.2f}")
    print(f"twin run / bare mj_step, all effects on = {b['run'] / b['bare']:.2f}   (goal <= 2.0)")


if __name__ == "__main__":
    main()
