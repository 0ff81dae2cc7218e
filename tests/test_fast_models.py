"""The fast models the fits use, each held against the MuJoCo run of the same case
(issue: NRMSE between the two below 1%): the harmonic steady state on its own, and as
the diagnosis sees it, through a measurement file and the keyphasor."""
import numpy as np
import pytest

from twin.analysis import measurement
from twin.analysis.signals import nrmse
from twin.effects import build_effects
from twin.sim.engine import Options, simulate
from twin.analysis.evaluate import HarmonicEvaluator
from twin.linear.harmonic import SteadyState

CASES = {
    "ump": {"ump": {"scale": 1.3, "field_angle": 1.0}},
    "ump_eddy": {"ump": {"scale": 1.3, "field_angle": 2.0}, "ump_eddy": {"tau": 2.0}},
    "anisotropy": {"anisotropy": {"delta1": 0.08, "delta2": -0.05}},
    "runout": {"runout": {"a11": 2e-6, "a12": 1e-6, "psi12": 0.5, "a23": 8e-7}},
    "all": {"ump": {"scale": 1.3, "field_angle": 1.0}, "ump_eddy": {"tau": 1.0},
            "anisotropy": {"delta1": 0.08, "delta2": -0.05}, "runout": {"a11": 2e-6, "psi11": 0.3}},
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request, tmp_path_factory):
    from twin.core.machine import Machine
    machine = Machine.reference().with_effects(CASES[request.param])
    names = list(CASES[request.param])
    res = simulate(machine, names, rpm=2210, duration=2.0, settle=0.2, options=Options(progress=False))
    path = tmp_path_factory.mktemp("fast") / f"{request.param}.csv.gz"
    measurement.write(res, path)
    return machine, names, res, path


def test_harmonic_steady_state_is_the_mujoco_run(case):
    machine, names, res, _ = case
    ss = SteadyState(machine, build_effects(machine, names), 2210 * np.pi / 30, float(res["slip_hz"][0]))
    err = nrmse(res.displacements(), ss.readings(res.t))
    assert err < 1e-4    # the issue asks for 1%; it is ~1e-7 (what is left is MuJoCo's RK4 error)


def test_the_diagnosis_model_of_a_record_is_the_mujoco_run(case):
    machine, names, res, path = case
    meas = measurement.read(path, machine)
    ev = HarmonicEvaluator(meas)
    ev.align(machine, names)
    err = nrmse(meas.displacements(), ev.signals(machine, names))
    assert err < 1e-4    # ~1e-5: the file's 6-digit values and the keyphasor's timing
