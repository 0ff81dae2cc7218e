"""The balance state as a fitted candidate, on records of the independent plant
(tests/plant.py): a changed unbalance is named ``unbalance`` (with the note that 1X
runout explains one speed equally), fitted to the truth, answered by a balancing
correction, and written by --apply so that the fitted machine reproduces the fit."""
import copy
import json
import math

import numpy as np
import pytest

import plant
from twin.analysis import measurement
from twin.analysis.diagnosis import applied_machine, diagnose
from twin.cli.main import main
from twin.core.machine import Machine
from twin.core.settings import configure
from twin.core.slip import slip_hz
from twin.core.units import RPM
from twin.effects import lookup

FS, DURATION, NOISE_M, OFFSET_M = 5000.0, 3.0, 0.3e-6, 5e-6


def balance_state(scale=1.0, plane2_turn_deg=0.0) -> dict:
    """The plant's machine values with the unbalance scaled, and plane 2's turned."""
    m = copy.deepcopy(plant.machine_values())
    u = m["unbalance"]
    u["plane1_g_mm"] = [scale * v for v in u["plane1_g_mm"]]
    U2 = scale * complex(*u["plane2_g_mm"]) * np.exp(1j * math.radians(plane2_turn_deg))
    u["plane2_g_mm"] = [U2.real, U2.imag]
    return m


def truth_g_mm(m) -> list[complex]:
    return [complex(*m["unbalance"][f"plane{j}_g_mm"]) for j in (1, 2)]


def write_record(path, rpm, m=None, seed=1, **kw):
    """A steady record of the plant at ``rpm``: 0.3 um probe noise, 5 um offsets, keyphasor."""
    w = rpm * RPM
    theta = lambda t: w * t
    readings = plant.record(FS, DURATION, theta, lambda t: np.full_like(t, w), lambda t: np.zeros_like(t),
                            m=m, **kw)
    n = readings.shape[1]
    t = np.arange(n) / FS
    rng = np.random.default_rng(seed)
    readings = readings + NOISE_M * rng.standard_normal(readings.shape) + rng.uniform(-OFFSET_M, OFFSET_M, (4, 1))
    f_slip = slip_hz(Machine.reference(), rpm)
    plant.write_csv(path, t, readings, np.full(n, rpm), np.full(n, f_slip), plant.keyphasor(theta(t)))
    return path


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """``records(name, rpm, m=..., **plant options)`` -> path, each made once."""
    root = tmp_path_factory.mktemp("balance")
    made = {}

    def make(name, rpm, m=None, **kw):
        if name not in made:
            made[name] = write_record(root / f"{name}.csv", rpm, m, seed=len(made) + 1, **kw)
        return made[name]
    return make


def diagnosed(path, machine=None):
    machine = machine or Machine.reference()
    return diagnose(measurement.read(path, machine), machine, [])


def runout_note(d) -> list[str]:
    return [n for n in d.notes if "runout" in n and "second speed" in n and "slow-roll" in n]


CHANGED = {   # name: (rpm, plant machine values)
    "scale_1.1_at_2304": (2304.0, balance_state(1.1)),
    "scale_1.1_at_2800": (2800.0, balance_state(1.1)),
    "plane2_turned_40deg_at_2304": (2304.0, balance_state(1.0, 40.0)),
}


@pytest.mark.parametrize("case", list(CHANGED))
def test_a_changed_balance_state_is_the_unbalance(records, case):
    rpm, m = CHANGED[case]
    d = diagnosed(records(case, rpm, m))
    assert d.verdict == ["unbalance"], d.format()
    fitted = d.fitted["unbalance"]
    for j, U in zip((1, 2), truth_g_mm(m)):
        got = complex(fitted[f"plane{j}_x_gmm"], fitted[f"plane{j}_y_gmm"])
        assert abs(got.real - U.real) < 0.1 * abs(U) and abs(got.imag - U.imag) < 0.1 * abs(U), (j, got, U)
    # one speed cannot tell it from 1X runout: said, with what would separate them
    assert len(runout_note(d)) == 1, d.notes
    assert d.nrmse_after < 1.25 * d.noise_floor_nrmse
    assert d.nrmse_after < d.nrmse / 3
    # the balancing answer cancels the fitted unbalance, plane by plane
    answer = d.to_dict()["balancing"]
    for j in (1, 2):
        U = complex(fitted[f"plane{j}_x_gmm"], fitted[f"plane{j}_y_gmm"])
        b = answer[f"plane{j}"]
        C = b["correction_g_mm"] * np.exp(1j * math.radians(b["correction_angle_deg"]))
        assert abs(C + U) < 1e-9 * abs(U) and 0 <= b["correction_angle_deg"] < 360
    assert "balancing     plane 1: add" in d.format() and "note          1X runout" in d.format()


def test_the_right_balance_state_gives_an_empty_verdict(records):
    d = diagnosed(records("null_at_2304", 2304.0))
    assert d.verdict == [], d.format()
    assert not any(c.significant for c in d.candidates)
    assert d.to_dict()["balancing"] is None
    # the only notes: the pull and its attenuation, which a 3 s record is too short to test
    assert d.notes and all(n.startswith("not tested: ump, ump_eddy") for n in d.notes), d.notes


def test_a_scale_setting_is_still_the_balance_state(records):
    """--set unbalance.scale=1.1 on the reference machine is the plant's unbalance x 1.1:
    nothing is missing."""
    rpm, m = CHANGED["scale_1.1_at_2800"]
    machine, names = configure(None, [], ["unbalance.scale=1.1"])
    assert names == []
    d = diagnose(measurement.read(records("scale_1.1_at_2800", rpm, m), machine), machine, [])
    assert d.verdict == [], d.format()


def test_2x_runout_with_the_right_unbalance_stays_runout(records):
    def runout(theta):
        rho1 = lambda phi: 1.5e-6 * np.cos(2 * phi + 0.4)
        rho2 = lambda phi: 1.0e-6 * np.cos(2 * phi - 1.0)
        return np.array([rho1(theta), rho1(theta - math.pi / 2), rho2(theta), rho2(theta - math.pi / 2)])
    d = diagnosed(records("runout_2x_at_2800", 2800.0, runout=runout))
    assert d.verdict == ["runout"], d.format()
    assert d.fitted["runout"]["a12"] == pytest.approx(1.5e-6, rel=0.1)
    assert d.fitted["runout"]["a22"] == pytest.approx(1.0e-6, rel=0.1)
    assert runout_note(d) == [] and d.to_dict()["balancing"] is None


def test_apply_writes_the_fitted_balance_state_and_the_error_falls_in_one_step(records, tmp_path):
    rpm, m = CHANGED["scale_1.1_at_2304"]
    path = records("scale_1.1_at_2304", rpm, m)
    fitted, d1, c1, d2 = (tmp_path / n for n in ("fitted.toml", "d1.json", "c1.json", "d2.json"))
    assert main(["diagnose", str(path), "--json", str(d1), "--apply", str(fitted)]) == 0
    first = json.loads(d1.read_text())
    assert first["verdict"] == ["unbalance"]
    assert first["applied"] == first["fitted"]          # what --apply wrote
    machine = Machine.load(fitted)
    # the balance state is the machine's own: [unbalance], no [effects.unbalance] left
    assert "unbalance" not in machine.effects
    for j in (1, 2):
        assert machine["unbalance"][f"plane{j}_g_mm"] == pytest.approx(
            [first["fitted"]["unbalance"][f"plane{j}_x_gmm"], first["fitted"]["unbalance"][f"plane{j}_y_gmm"]])
    assert main(["compare", str(path), "--machine", str(fitted), "--json", str(c1)]) == 0
    assert json.loads(c1.read_text())["nrmse"] == pytest.approx(first["nrmse_after"], rel=0.01)
    assert main(["diagnose", str(path), "--machine", str(fitted), "--json", str(d2)]) == 0
    again = json.loads(d2.read_text())
    assert again["verdict"] == [] and again["nrmse"] == pytest.approx(first["nrmse_after"], rel=0.01)


def test_apply_folds_a_scale_into_the_written_balance_state(records):
    """A machine whose [effects.unbalance] scales the file's unbalance: the fitted values are
    the totals, written into [unbalance] with the scale gone."""
    rpm, m = CHANGED["plane2_turned_40deg_at_2304"]
    machine = Machine.reference().with_effects({"unbalance": {"scale": 0.8}})
    d = diagnosed(records("plane2_turned_40deg_at_2304", rpm, m), machine)
    assert d.verdict == ["unbalance"]
    written = applied_machine(d, machine)
    assert "unbalance" not in written.effects
    reloaded = Machine(written.data, "fitted")
    effect = lookup("unbalance")(reloaded, reloaded.effects.get("unbalance", {}))
    for j, U in zip((1, 2), effect.U):
        f = d.fitted["unbalance"]
        assert U == pytest.approx(complex(f[f"plane{j}_x_gmm"], f[f"plane{j}_y_gmm"]) * 1e-6, rel=1e-12)
        assert abs(U * 1e6 - truth_g_mm(m)[j - 1]) < 0.1 * abs(truth_g_mm(m)[j - 1])


def test_the_unbalance_parameters():
    """Unset components are the machine file's times the scale; set ones are the total."""
    ref = Machine.reference()
    u = lookup("unbalance")(ref, {"scale": 2.0, "plane1_x_gmm": 10.0})
    assert u.U[0] == pytest.approx(complex(10.0, 0.0) * 1e-6)
    assert u.U[1] == pytest.approx(2 * complex(23.0, 12.0) * 1e-6)
    assert lookup("unbalance")(ref, {}).U == (ref.unbalance_kgm(1), ref.unbalance_kgm(2))
    assert sorted(p for p, spec in lookup("unbalance").params.items() if spec.fit) == [
        "plane1_x_gmm", "plane1_y_gmm", "plane2_x_gmm", "plane2_y_gmm"]
