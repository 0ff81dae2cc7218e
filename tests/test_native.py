"""A composition's machine code kept beside numba's cache (twin.sim.native): a new process
links it without numba's loader and runs the same record; a bad file falls back to numba."""
import os
import subprocess
import sys

RUN = """
import hashlib, sys
from twin.core.machine import Machine
from twin.sim.engine import Options, simulate
r = simulate(Machine.reference().with_effects({"runout": {"a12": 1e-6}}), ["ump", "runout"], rpm=2200,
             duration=0.05, settle=0.01, options=Options(progress=False))
print(hashlib.sha1(r["x1"].tobytes() + r["y2"].tobytes()).hexdigest(), "scipy.linalg" in sys.modules, r.meta["compiled"])
"""


def test_a_kept_composition_is_linked_without_numba_and_runs_the_same(tmp_path):
    env = dict(os.environ, TWIN_CACHE_DIR=str(tmp_path))

    def run():
        return subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True,
                              check=True).stdout.split()

    first = run()                       # compiles, and keeps the machine code
    kept = list(tmp_path.glob("laws_*.native"))
    assert len(kept) == 1 and first[2] == "True"
    # linked natively: numba's typing and target (which import scipy.linalg) never load
    assert run() == [first[0], "False", "True"]
    kept[0].write_bytes(b"not a kept composition")
    third = run()                       # a bad file: numba's own cache, the same record
    assert third[0] == first[0] and third[2] == "True"
