"""The compiled callback against the same laws run as Python, and a law numba cannot compile."""
import math
import warnings

import numpy as np
import pytest

from twin.effects import Effect, register, unregister
from twin.effects.base import THETA
from twin.sim.engine import Options, Simulation, simulate
from twin.core.profile import SpeedProfile

MACHINE_EFFECTS = {"ump": {"scale": 1.3, "field_angle": 1.0}, "anisotropy": {"delta1": 0.08},
                   "runout": {"a11": 1e-6}}


@pytest.mark.parametrize("controller", ["continuous", "digital"])
def test_compiled_and_interpreted_laws_give_the_same_record(machine, controller):
    m = machine.with_effects(MACHINE_EFFECTS)
    out = {}
    for compiled in (True, False):
        res = simulate(m, list(MACHINE_EFFECTS), rpm=2200, duration=0.05, settle=0.01,
                       options=Options(progress=False, compiled=compiled, controller=controller))
        assert res.meta["compiled"] is compiled
        out[compiled] = res
    for k in out[True].channels:
        np.testing.assert_allclose(out[False][k], out[True][k], rtol=1e-9, atol=1e-15 * np.max(np.abs(out[True][k])))


def rotating_force(x, p, f, dx):
    """p = (zeta m, F N): a force F turning with the rotor."""
    f[0, 0], f[0, 1], f[0, 2] = p[0], p[1] * math.cos(x[THETA]), p[1] * math.sin(x[THETA])


class _Table:
    """Not something numba can type."""
    def __init__(self, v):
        self.v = v


TABLE = _Table(0.5)


def rotating_force_uncompilable(x, p, f, dx):
    f[0, 0], f[0, 1], f[0, 2] = p[0], TABLE.v * math.cos(x[THETA]), TABLE.v * math.sin(x[THETA])


def _effect(name, law):
    return type(name, (Effect,), {"name": name, "planes": ("plane",), "law": staticmethod(law),
                                  "law_params": lambda self, at: [0.1, 0.5]})


def test_a_law_numba_cannot_compile_runs_interpreted_with_a_warning(machine):
    register(_effect("rot_test", rotating_force))
    register(_effect("rot_py_test", rotating_force_uncompilable))
    try:
        prof = SpeedProfile.constant(machine, 2000.0, 0.02)
        good = Simulation(machine, ["rot_test"], Options(progress=False)).run(prof)
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            sim = Simulation(machine, ["rot_py_test"], Options(progress=False))
            slow = sim.run(prof)
        assert not slow.meta["compiled"] and "rot_py_test" in slow.meta["interpreted_because"]
        assert any("rot_py_test" in str(x.message) for x in w)
        np.testing.assert_allclose(slow["x1"], good["x1"], rtol=1e-9, atol=1e-18)
    finally:
        unregister("rot_test")
        unregister("rot_py_test")


def test_an_effect_without_a_law_is_refused_by_name(machine):
    register(type("lawless_test", (Effect,), {"name": "lawless_test", "planes": ("p",)}))
    try:
        with pytest.raises(TypeError, match="'lawless_test' has no law"):
            Simulation(machine, ["lawless_test"], Options(progress=False)).run(SpeedProfile.constant(machine, 2000, 0.01))
    finally:
        unregister("lawless_test")


EFFECT_MODULE = '''
from twin.effects import Effect, register

FORCE = {force}


def push(x, p, f, dx):
    f[0, 0], f[0, 1] = 0.1, FORCE


@register
class Push(Effect):
    name = "push_test"
    planes = ("p",)
    law = staticmethod(push)
'''

RUN = ("import sys; sys.path.insert(0, {here!r}); import push_effect; from twin.sim.engine import Options, simulate; "
       "from twin.core.machine import Machine; "
       "r = simulate(Machine.reference(), ['push_test'], rpm=1000, duration=0.01, settle=0.0, "
       "options=Options(progress=False)); print(r['force.push_test.p.x'][0], r.meta['compiled'])")


@pytest.mark.slow
def test_compositions_are_cached_across_processes_and_an_edited_law_is_recompiled(tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, TWIN_CACHE_DIR=str(tmp_path / "cache"))

    def run(force):
        (tmp_path / "push_effect.py").write_text(EFFECT_MODULE.format(force=force))
        out = subprocess.run([sys.executable, "-c", RUN.format(here=str(tmp_path))], env=env,
                             capture_output=True, text=True, check=True).stdout.split()
        return float(out[0]), out[1], sorted(p.name for p in (tmp_path / "cache").glob("laws_*.py"))

    f1, c1, files1 = run(1.0)
    f2, c2, files2 = run(1.0)
    f3, c3, files3 = run(2.0)
    assert (f1, f2, f3) == (1.0, 1.0, 2.0) and c1 == c2 == c3 == "True"
    assert len(files1) == 1 and files2 == files1          # the second process reused it
    assert len(files3) == 2                                 # the edited law is a new composition
    assert any((tmp_path / "cache" / "__pycache__").glob(files1[0][:-3] + ".callback-*.nbi"))


CALLS = r"""
import re
from twin.core.machine import Machine
from twin.sim.engine import Options, Simulation
ir = Simulation(Machine.reference(), ["ump", "anisotropy"], Options(progress=False)).kernel.callback.inspect_llvm()
functions = re.findall(r"\ndefine [^@]*@([^(]+)\(.*?\n}\n", ir, re.S)
bodies = re.findall(r"\ndefine [^@]*@[^(]+\(.*?\n}\n", ir, re.S)
stage = next(body for name, body in zip(functions, bodies) if re.search(r"\d+stageB", name))
print(sorted({name[:int(n)] for n, name in re.findall(r"call [^@]*@_ZN4twin3sim6kernel(\d+)(\w+)", stage)}))
"""


@pytest.mark.slow
def test_the_compiled_stage_calls_none_of_its_steps(tmp_path):
    # the steps of stage are inlined (a call in every stage cost ~3% of a step); only the
    # work of a sample instant that is not done every step stays out of line
    import os
    import subprocess
    import sys

    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")   # no cache: numba keeps the IR of what it compiles
    out = subprocess.run([sys.executable, "-c", CALLS], env=dict(os.environ, TWIN_CACHE_DIR=str(not_a_folder)),
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['_record', '_tick']"
