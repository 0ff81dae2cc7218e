"""Modes from running records (twin.analysis.running_modes, ``twin ringing``) on records of
the independent plant (tests/plant.py): broadband process forces at the bearings (0.3 N
RMS, 5-300 Hz) ring the rotor at 2304 rpm for 30 s at 5 kHz with 0.3 um of probe noise.
The measured modes are held against the linear model's eigenvalues (33.33 Hz, zeta 0.120,
cylindrical; the conical pair 50.25 / 50.84 Hz, zeta 0.179)."""
import json

import numpy as np
import pytest

import plant
from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose
from twin.analysis.modes import rotor_modes
from twin.analysis.running_modes import running_modes
from twin.cli.main import main
from twin.core.errors import RecordTooShort
from twin.core.machine import Machine

FS, RPM, DURATION, NOISE_UM, FORCE_N = 5000.0, 2304.0, 30.0, 0.3, 0.3


def plant_record(path, seed, force_n=FORCE_N, duration=DURATION, **plant_values):
    w = RPM * np.pi / 30
    forces = plant.process_forces(np.random.default_rng(seed), FS, duration, force_n) if force_n else None
    readings = plant.record(FS, duration, lambda t: w * t, lambda t: np.full_like(t, w), np.zeros_like,
                            forces=forces, **plant_values)
    readings = readings + NOISE_UM * 1e-6 * np.random.default_rng(seed + 1000).normal(size=readings.shape)
    t = np.arange(readings.shape[1]) / FS
    slip = float(plant.slip_at(RPM))
    plant.write_csv(path, t, readings, np.full_like(t, RPM), np.full_like(t, slip), plant.keyphasor(w * t))
    return path


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


@pytest.fixture(scope="module")
def reference(tmp_path_factory, machine):
    path = plant_record(tmp_path_factory.mktemp("ringing") / "reference.csv", seed=11)
    return path, running_modes(measurement.read(path, machine), machine, [])


@pytest.fixture(scope="module")
def stiffer_magnets(tmp_path_factory, machine):
    path = plant_record(tmp_path_factory.mktemp("ringing") / "k_s.csv", seed=21, k_s_scale=1.08)
    return running_modes(measurement.read(path, machine), machine, [])


def model_pair(machine, shape):
    """(mean f Hz, mean zeta) of the linear model's forward and backward modes of a shape at RPM."""
    modes = [m for m in rotor_modes(machine, [], RPM).modes if m.shape == shape]
    return np.mean([m.freq_hz for m in modes]), np.mean([m.zeta for m in modes])


@pytest.mark.slow
def test_both_modes_of_the_reference_plant_are_found(reference, machine):
    """Frequencies within 1% and damping within 20% of the model's eigenvalues, the shapes
    from the planes' phase, both senses of whirl rung (an isotropic pair)."""
    _, result = reference
    assert [m.fit.shape for m in result.modes] == ["cylindrical", "conical"]
    for m in result.modes:
        f, zeta = model_pair(machine, m.fit.shape)
        assert m.fit.freq_hz == pytest.approx(f, rel=0.01)
        assert m.fit.zeta == pytest.approx(zeta, rel=0.2)
        assert m.model_freq_hz == pytest.approx(f, rel=1e-9)
        assert abs(m.fit.freq_hz - f) < 3 * m.fit.freq_stderr_hz          # the stated uncertainty holds it
        assert m.fit.whirl == "forward and backward"
    cylindrical, conical = result.modes
    assert cylindrical.fit.plane_ratio.real > 0.8 and conical.fit.plane_ratio.real < -0.8


@pytest.mark.slow
def test_stiffer_magnets_are_read_from_the_modes(stiffer_magnets, machine):
    """k_s 8% above the file's: both modes fall below the model's, k_s is among the values
    that move them (with the mass and the inertia), and k_s alone put on both modes comes
    back within 3% of the truth."""
    for m in stiffer_magnets.modes:
        assert m.fit.freq_hz < m.model_freq_hz
        moving = [s.value for s in m.sensitivities if abs(s.freq_hz_per_pct) > 0.02]
        assert "k_s" in moving
        assert ("rotor.mass" if m.fit.shape == "cylindrical" else "rotor.J_transverse") in moving
    k_s = next(s for s in stiffer_magnets.single_values if s.value == "k_s")
    assert k_s.change == pytest.approx(0.08, abs=0.03)
    assert k_s.chi2 < 6.6                                     # one value explains both modes (1 dof, 1%)


@pytest.mark.slow
def test_a_record_without_process_forces_claims_no_mode(tmp_path, machine):
    path = plant_record(tmp_path / "quiet.csv", seed=13, force_n=0.0, duration=10.0)
    result = running_modes(measurement.read(path, machine), machine, [])
    assert result.modes == []
    assert all(u.peak_over_noise < u.threshold for u in result.unclaimed)
    assert "none rung above the probe noise" in result.format()


def test_a_short_record_is_refused(tmp_path, machine):
    path = plant_record(tmp_path / "short.csv", seed=14, duration=1.0)
    with pytest.raises(RecordTooShort, match="resolves its modes"):
        running_modes(measurement.read(path, machine), machine, [])


@pytest.mark.slow
def test_ringing_command_text_and_json(reference, tmp_path, capsys):
    path, _ = reference
    out = tmp_path / "modes.json"
    assert main(["ringing", str(path), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "cylindrical 33." in text and "conical 5" in text and "k_s" in text
    data = json.loads(out.read_text())
    assert [m["shape"] for m in data["modes"]] == ["cylindrical", "conical"]
    assert {s["value"] for s in data["modes"][0]["sensitivities"]} >= {"k_s", "rotor.mass"}


@pytest.mark.slow
def test_the_diagnosis_names_a_rung_mode(tmp_path, machine):
    """The diagnosis' residual note: a peak at the model's mode is the mode rung by the
    broadband forces, and twin ringing reads it (a record of 8 s)."""
    path = plant_record(tmp_path / "rung.csv", seed=3, duration=8.0)
    d = diagnose(measurement.read(path, machine), machine, [])
    assert not d.residual_white
    assert "mode" in d.residual_left and "rung by broadband forces" in d.residual_left
    assert "twin ringing" in d.residual_left
