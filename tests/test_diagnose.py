"""Diagnosis on data with a hidden effect that the twin makes itself (``twin simulate``
with the effect on), diagnosed with the effect off."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from twin.analysis import measurement
from twin.cli.main import main
from twin.analysis.diagnosis import diagnose
from twin.effects.base import station
from twin.core.machine import Machine

# a measurement made outside the project (tests/data/README.md)
EXAMPLE = Path(__file__).resolve().parent / "data" / "example_ump_2200rpm.csv.gz"
NOISE = ["--noise-um", "0.3", "--offset-um", "5", "--seed", "3", "--settle", "1"]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Simulate a record once per case: ``made(name, args)`` -> path."""
    root = tmp_path_factory.mktemp("hidden")
    cache = {}

    def make(name, args):
        if name not in cache:
            p = root / f"{name}.csv.gz"
            assert main(["simulate", *args, *NOISE, "--out", str(p)]) == 0
            cache[name] = p
        return cache[name]
    return make


def run(path, machine=None, names=(), **options):
    machine = machine or Machine.reference()
    return diagnose(measurement.read(path, machine), machine, list(names), **options)


def params(rep, effect):
    c = rep.candidate(effect)
    return {**{f"{e}.{k}": v for e, p in c.others.items() for k, v in p.items()}, **c.params}


def angle_close(a, b, period=2 * math.pi, tol=0.1):
    d = (a - b + period / 2) % period - period / 2
    return abs(d) < tol


def assert_found(rep, effect):
    assert rep.verdict and rep.verdict[0] == effect, rep.verdict
    assert rep.candidates[0].effect == effect and rep.candidates[0].significant
    # the error falls at least three-fold, to within twice the noise floor
    assert rep.nrmse_after < rep.nrmse / 3
    assert rep.nrmse_after < 2 * rep.noise_floor_nrmse


def test_hidden_ump_is_found_and_fitted(made):
    # one beat period at least: 1/f_slip = 14.7 s at 2304 rpm
    p = made("ump", ["--rpm", "2304", "--duration", "15", "--effects", "ump",
                     "--set", "ump.scale=1.3", "--set", "ump.field_angle=2.1"])
    rep = run(p)
    assert_found(rep, "ump")
    f = params(rep, "ump")
    assert f["scale"] == pytest.approx(1.3, rel=0.1)
    assert angle_close(f["field_angle"], 2.1, period=math.pi)
    assert "f + f_slip" in rep.candidates[0].evidence and "beat at f_slip" in rep.candidates[0].evidence


def test_hidden_anisotropy_is_found_and_fitted(made):
    p = made("aniso", ["--rpm", "2000", "--duration", "3", "--effects", "anisotropy",
                       "--set", "anisotropy.delta1=0.08", "--set", "anisotropy.delta2=-0.05"])
    rep = run(p)
    assert_found(rep, "anisotropy")
    f = params(rep, "anisotropy")
    assert f["delta1"] == pytest.approx(0.08, rel=0.1)
    assert f["delta2"] == pytest.approx(-0.05, rel=0.1)


def test_hidden_runout_is_found_and_fitted(made):
    # 3100 rpm: the keyphasor pulses sample the crossings at spread sub-sample phases
    # (at 3000 rpm, 100 samples a revolution, a 1X runout and half a sample of
    # keyphasor phase cannot be told apart)
    p = made("runout", ["--rpm", "3100", "--duration", "3", "--effects", "runout",
                        "--set", "runout.a11=2e-6", "--set", "runout.psi11=0.5",
                        "--set", "runout.a12=1e-6", "--set", "runout.psi12=1.0",
                        "--set", "runout.a23=0.8e-6", "--set", "runout.psi23=2.0"])
    rep = run(p)
    # at one speed the 1X runout is a change of the 1X response, which the verdict names a
    # balance state (the least-known number of any machine), saying 1X runout does as well;
    # the runout keeps its 2X and 3X, the orders it alone explains
    assert rep.verdict == ["unbalance", "runout"]
    assert any("at one speed 1X runout explains it equally" in n for n in rep.notes)
    f = rep.fitted["runout"]
    for k, a, psi in (("12", 1e-6, 1.0), ("23", 0.8e-6, 2.0)):
        assert f[f"a{k}"] == pytest.approx(a, rel=0.1)
        assert angle_close(f[f"psi{k}"], psi)
    assert f["a11"] == f["a21"] == 0.0
    for k in ("13", "22"):
        assert f[f"a{k}"] < 0.1 * 0.8e-6
    assert rep.nrmse_after < 1.25 * rep.noise_floor_nrmse


def test_hidden_ump_eddy_is_found_and_fitted(made):
    # low speed (small slip, below the slip table) and a long rotor time constant:
    # x = 2 pi f_slip tau = 1.2; the record holds one beat period (16.1 s)
    p = made("eddy", ["--rpm", "2200", "--duration", "16.5", "--effects", "ump,ump_eddy",
                      "--set", "ump.scale=1.3", "--set", "ump.field_angle=2.0", "--set", "ump_eddy.tau=3.0"])
    rep = run(p)
    assert_found(rep, "ump_eddy")
    f = params(rep, "ump_eddy")
    assert f["tau"] == pytest.approx(3.0, rel=0.1)
    assert f["ump.scale"] == pytest.approx(1.3, rel=0.1)
    assert angle_close(f["ump.field_angle"], 2.0, period=math.pi)


def test_null_case_has_an_empty_verdict(made):
    p = made("null", ["--rpm", "2500", "--duration", "3"])
    rep = run(p)
    assert rep.verdict == []
    # too short for the pull (one beat period, 1/f_slip = 12.2 s): said, not silently skipped
    from twin.core.slip import slip_hz
    sk = {s.effect: s for s in rep.skipped}
    f_slip = slip_hz(Machine.reference(), 2500)
    assert set(sk) == {"ump", "ump_eddy"} and sk["ump"].needs_s == pytest.approx(1 / f_slip, rel=0.01)
    assert rep.nrmse < 2 * rep.noise_floor_nrmse
    assert not any(c.significant for c in rep.candidates)


def test_foundation_tone_is_unexplained(made, tmp_path):
    # a tone at a fixed 23 Hz, unrelated to the speed, on the x probes of plane 1
    p = made("null", ["--rpm", "2500", "--duration", "3"])
    res = measurement.read(p, Machine.reference())
    tone = 2e-6 * np.sin(2 * np.pi * 23.0 * res.t + 0.3)
    q = tmp_path / "tone.csv.gz"
    measurement.write(res.with_channels(x1=res["x1"] + tone), q)
    rep = run(q)
    assert rep.verdict == []
    u = rep.unexplained[0]
    assert u.frequency_hz == pytest.approx(23.0, abs=0.2)
    assert u.amplitude_m == pytest.approx(2e-6, rel=0.15)
    assert "x1" in u.channels


def test_external_example_is_the_motor_pull():
    meta = json.loads(EXAMPLE.with_name("example_ump_2200rpm.json").read_text())
    rep = run(EXAMPLE)
    assert_found(rep, "ump")
    assert params(rep, "ump")["scale"] == pytest.approx(meta["effects"]["ump"]["scale"], rel=0.05)


@pytest.mark.slow
def test_two_effects_apply_writes_the_joint_fit(made, tmp_path):
    """--apply writes every effect of the verdict with the values fitted jointly: the fitted
    machine compares at the diagnosis's nrmse_after, so the error falls in one step (one
    effect with its single-effect fit left the pull out and biased delta2)."""
    p = made("two", ["--rpm", "2304", "--duration", "15", "--effects", "ump,anisotropy",
                     "--set", "ump.scale=1.3", "--set", "ump.field_angle=0.4",
                     "--set", "anisotropy.delta1=0.06", "--set", "anisotropy.delta2=0.04"])
    fitted, out1, cmp = tmp_path / "fitted.toml", tmp_path / "d1.json", tmp_path / "c.json"
    assert main(["diagnose", str(p), "--json", str(out1), "--apply", str(fitted)]) == 0
    d1 = json.loads(out1.read_text())
    assert sorted(d1["verdict"]) == ["anisotropy", "ump"]
    assert d1["applied"] == d1["fitted"]
    machine = Machine.load(fitted)
    assert set(machine.effects) == {"anisotropy", "ump"}
    for e in ("anisotropy", "ump"):
        assert machine.effects[e] == pytest.approx(d1["fitted"][e], rel=1e-12)
    assert machine.effects["anisotropy"]["delta1"] == pytest.approx(0.06, rel=0.05)
    assert machine.effects["anisotropy"]["delta2"] == pytest.approx(0.04, rel=0.05)
    assert machine.effects["ump"]["scale"] == pytest.approx(1.3, rel=0.05)
    assert d1["nrmse_after"] < 1.25 * d1["noise_floor_nrmse"]
    # the JSON carries the fields the issue names
    for k in ("measurement", "model_effects", "nrmse", "noise_floor_nrmse", "candidates", "unexplained", "verdict"):
        assert k in d1
    for k in ("effect", "params", "nrmse", "significant", "evidence"):
        assert k in d1["candidates"][0]
    # compare on the fitted machine: the error the diagnosis reported, in one step
    assert main(["compare", str(p), "--machine", str(fitted), "--json", str(cmp)]) == 0
    assert json.loads(cmp.read_text())["nrmse"] == pytest.approx(d1["nrmse_after"], rel=0.01)


def test_apply_refuses_to_overwrite_an_input(made):
    p = made("null", ["--rpm", "2500", "--duration", "3"])
    assert main(["diagnose", str(p), "--apply", str(p)]) == 2


def cross_stiffness(x, p, f, dx):
    """A user's law: p = (zeta m, k_xy N/m), F = k_xy (y, -x) at zeta."""
    dx_b, dy_b = station(x, p[0])
    f[0, 0], f[0, 1], f[0, 2] = p[0], p[1] * dy_b, -p[1] * dx_b


@pytest.mark.slow
def test_a_users_own_effect_joins_the_diagnosis(tmp_path):
    from twin.effects import Effect, Param, register, unregister

    @register
    class CrossStiffness(Effect):
        """A cross-coupled stiffness at bearing 1 (a seal, say)."""
        name = "cross_stiffness_test"
        signature = "a cross-coupled stiffness at bearing 1"
        params = {"k_xy": Param(0.0, "N/m", "cross-coupled stiffness", lo=-1e5, hi=1e5, step=4e3)}
        planes = ("bearing1",)
        law = staticmethod(cross_stiffness)

        def law_params(self, at):
            return [self.machine["geometry"]["bearing1_z"], self.p["k_xy"]]

    try:
        p = tmp_path / "own.csv.gz"
        assert main(["simulate", "--rpm", "2000", "--duration", "0.6", "--effects", "cross_stiffness_test",
                     "--set", "cross_stiffness_test.k_xy=15000", "--noise-um", "0.3", "--seed", "2",
                     "--settle", "0.5", "--out", str(p)]) == 0
        rep = run(p, max_effects=1)     # one round: each of its candidates by MuJoCo runs
        # the user's effect is fitted and tested like the catalogue's; at one speed its 1X
        # change is also a balance state's, so either names the record (the statistics of
        # a fit by MuJoCo runs and one on the lines differ by their stretch's length)
        own = rep.candidate("cross_stiffness_test")
        assert own.test.statistic > own.test.threshold
        assert rep.verdict in (["cross_stiffness_test"], ["unbalance"])
        assert params(rep, "cross_stiffness_test")["k_xy"] == pytest.approx(15000, rel=0.1)
    finally:
        unregister("cross_stiffness_test")


def test_the_diagnosis_never_asks_which_evaluator_it_has():
    """No isinstance/hasattr in the diagnosis, and no private attribute of another object."""
    import ast
    import twin.analysis.diagnosis as package
    for path in Path(package.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        asked = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        assert not asked & {"isinstance", "hasattr", "getattr"}, path.name
        private = [n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr.startswith("_")
                   and not n.attr.startswith("__") and not (isinstance(n.value, ast.Name) and n.value.id == "self")]
        assert not private, (path.name, private)


def test_both_evaluators_implement_the_interface():
    from twin.analysis.evaluator import Evaluator
    from twin.analysis.harmonic_evaluator import HarmonicEvaluator
    from twin.analysis.time_domain_evaluator import TimeDomainEvaluator
    for cls in (HarmonicEvaluator, TimeDomainEvaluator):
        assert issubclass(cls, Evaluator) and not cls.__abstractmethods__, cls
