"""Scripted spin-downs, Bode analysis, critical speeds, and the slip table."""
import json

import numpy as np
import pytest

from twin.analysis import measurement
from twin.analysis.bode import bode, linear_bode_peaks
from twin.cli.main import main
from twin.effects import build_effects
from twin.linear.model import critical_speeds
from twin.core.machine import Machine
from twin.core.slip import slip_hz


def test_slip_table_interpolation_and_extrapolation(machine):
    # paper T5 mid values inside the table, f ~ speed^2 outside it
    assert slip_hz(machine, 2304) == pytest.approx(0.068)
    assert slip_hz(machine, 3538) == pytest.approx(0.216)
    assert slip_hz(machine, (3538 + 3915) / 2) == pytest.approx((0.216 + 0.275) / 2)
    assert slip_hz(machine, 2200) == pytest.approx(0.068 * (2200 / 2304) ** 2)
    assert slip_hz(machine, 1152) == pytest.approx(0.068 / 4)
    assert slip_hz(machine, 12000) == pytest.approx(0.5 * (1.859 + 2.179) * (12000 / 10210) ** 2)


@pytest.fixture(scope="module")
def spin_down(tmp_path_factory):
    d = tmp_path_factory.mktemp("spin")

    def run(name, extra=()):
        p = d / f"{name}.csv.gz"
        assert main(["spin", "--from", "3600", "--to", "1600", "--rate", "200", "--noise-um", "0.3",
                     "--seed", "1", *extra, "--out", str(p)]) == 0
        return p
    return run


def test_spin_down_peaks_at_the_damped_critical_speeds(spin_down, tmp_path):
    p = spin_down("iso")
    res = measurement.read(p)
    # the drive applies torque: speed follows the ramp from the dynamics, a little behind
    ref = 3600 - 200 * res.t
    assert np.max(np.abs(res["speed_rpm"] - ref)) < 20
    j = tmp_path / "b.json"
    assert main(["bode", str(p), "--json", str(j)]) == 0
    crit = json.loads(j.read_text())["critical_speeds_rpm"]
    lin = [c["rpm"] for c in critical_speeds(Machine.reference(), build_effects(Machine.reference(), []))]
    assert len(crit["x1"]) == 2
    for got, want in zip(crit["x1"], lin):
        assert got == pytest.approx(want, rel=0.03)
    assert crit["x2"][0] == pytest.approx(lin[0], rel=0.03)


def test_anisotropy_splits_x_and_y_as_the_linear_model_predicts(spin_down):
    p = spin_down("aniso", ["--effects", "anisotropy", "--set", "anisotropy.delta1=0.1",
                            "--set", "anisotropy.delta2=0.1"])
    crit = bode(measurement.read(p)).critical_speeds_rpm
    m = Machine.reference().with_effects({"anisotropy": {"delta1": 0.1, "delta2": 0.1}})
    eff = build_effects(m, ["anisotropy"])
    for ch in ("x1", "y1"):
        want = linear_bode_peaks(m, eff, ch)
        assert len(crit[ch]) == len(want) == 2
        for got, w in zip(crit[ch], want):
            assert got == pytest.approx(w, rel=0.03)
    # x softer (gain 1 - delta): its peaks come lower, split by ~13% on the first pair
    assert crit["x1"][0] < 0.92 * crit["y1"][0] and crit["x1"][1] < crit["y1"][1]


@pytest.mark.slow
def test_spin_down_with_hidden_anisotropy_is_diagnosed(tmp_path):
    p = tmp_path / "sd.csv.gz"
    assert main(["spin", "--from", "2250", "--to", "1750", "--rate", "500", "--effects", "anisotropy",
                 "--set", "anisotropy.delta1=0.08", "--set", "anisotropy.delta2=-0.05", "--noise-um", "0.3",
                 "--seed", "2", "--settle", "0.5", "--out", str(p)]) == 0
    j = tmp_path / "d.json"
    assert main(["diagnose", str(p), "--json", str(j)]) == 0
    rep = json.loads(j.read_text())
    assert rep["verdict"][:1] == ["anisotropy"]
    c = rep["candidates"][0]
    assert c["params"]["delta1"] == pytest.approx(0.08, rel=0.15)
    assert c["params"]["delta2"] == pytest.approx(-0.05, rel=0.15)
    # compare on the ramp with the effect: down to the noise
    jc = tmp_path / "c.json"
    assert main(["compare", str(p), "--effects", "anisotropy", "--set", "anisotropy.delta1=0.08",
                 "--set", "anisotropy.delta2=-0.05", "--json", str(jc)]) == 0
    cmp_ = json.loads(jc.read_text())
    assert cmp_["engine"] == "mujoco" and cmp_["nrmse"] < 2 * cmp_["noise_floor_nrmse"]
