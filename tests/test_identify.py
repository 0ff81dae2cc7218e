"""Commissioning: injection records (the twin's, and the independent plant's of tests/plant.py)
read, their measured responses held against the model, and the model updated from them.

The plant's records break the twin's assumptions where the issue asks: an amplifier of
1.2 kHz, a one-sample delay, a negative stiffness off by 8%, an amplifier of two stages
(which no effect of the catalogue describes). Each test asserts the whole verdict."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plant import injection_record, machine_values, multisine, write_injection_csv
from twin.analysis import measurement
from twin.analysis.identify import identify
from twin.analysis.identify.measured import responses
from twin.analysis.identify.updating import machine_with
from twin.cli.main import main
from twin.core.machine import Machine
from twin.core.result import Result
from twin.effects import build_effects
from twin.linear.model import LinearModel
from twin.linear.responses import injection_responses
from twin.linear.stability import analyse, loop_model, zone
from twin.sim import injection

FS = 10000.0
PERIOD = 0.4                    # s: lines 2.5 Hz apart
PERIODS = 6
NOISE_V, NOISE_A = 2e-3, 2e-3   # V and A RMS, white, on the probes' signals and the currents


def plant_lines():
    return np.unique(np.round(np.geomspace(5.0, 2000.0, 40) / (1 / PERIOD))) / PERIOD


def plant_record(tmp_path, name, seed=1, rpm=0.0, **plant):
    """The plant's injection record of a 0.2 V rms multisine into b1x at the sensor signal,
    written as a DAQ would (no sidecar); read back with its period given."""
    rng = np.random.default_rng(seed)
    lines = plant_lines()
    signal = multisine(lines, 0.2, rng)
    t, probes, currents, columns = injection_record(FS, PERIOD * PERIODS, {(0, "v"): signal}, settle=1.0,
                                                    noise_v=NOISE_V, noise_a=NOISE_A, rng=rng, rpm=rpm, **plant)
    path = tmp_path / f"{name}.csv"
    write_injection_csv(path, t, probes, currents, columns, rpm=rpm)
    return path


def true_peak(rpm=0.0, k_s_scale=1.0, amplifier_hz=0.0, delay_s=0.0) -> float:
    """The plant's own b1x sensitivity peak: the linear model with the plant's values."""
    machine = machine_with(Machine.load(), {"k_s": k_s_scale})
    effects = {**({"amplifier_lag": {"bandwidth_hz": amplifier_hz}} if amplifier_hz else {}),
               **({"delay": {"delay_s": delay_s}} if delay_s else {})}
    machine = machine.with_effects({**machine.effects, **effects})
    return analyse(loop_model(machine, list(effects), rpm), rpm, []).axes["b1x"].sensitivity_peak


def identified(path, fit=True):
    machine = Machine.load()
    record = measurement.read(path, machine)
    return identify([record], machine, [], fit=fit, period_s=PERIOD)


def changed(result) -> dict[str, object]:
    return {c.name: c for c in result.update.changes}


@pytest.mark.slow
def test_plant_amplifier_and_delay_found(tmp_path):
    """A 1.2 kHz amplifier and a one-sample delay (100 us at 10 kHz): both found, each within
    10%, nothing else claimed, and the updated model holds the lines."""
    result = identified(plant_record(tmp_path, "lags", amplifier_hz=1200.0, delay_s=1e-4))
    changes = changed(result)
    assert set(changes) == {"amplifier_lag", "delay"}
    assert changes["amplifier_lag"].value == pytest.approx(1200.0, rel=0.10)
    assert changes["delay"].value == pytest.approx(1e-4, rel=0.10)
    assert not result.update.partial
    assert result.updated_axes[0].sensitivity.holds
    assert not result.axes[0].sensitivity.holds       # the file's model did not
    peak, source = result.graded()["b1x"]
    assert "updated model" in source
    assert peak.value == pytest.approx(true_peak(amplifier_hz=1200.0, delay_s=1e-4), rel=0.02)
    assert peak.zone == zone(true_peak(amplifier_hz=1200.0, delay_s=1e-4))


@pytest.mark.slow
def test_plant_at_speed_with_a_lag_and_a_stiffness_error(tmp_path):
    """At 3000 rpm (the gyroscopic coupling in the plant), a 1.2 kHz amplifier and k_s 5%
    high: both found (the lag within 10%, k_s within 2%), nothing else, the error in the
    band after the update, and the graded peak within 2% of the plant's own."""
    truth = {"k_s_scale": 1.05, "amplifier_hz": 1200.0}
    result = identified(plant_record(tmp_path, "speed", rpm=3000.0, **truth))
    changes = changed(result)
    assert set(changes) == {"amplifier_lag", "k_s"}
    assert changes["amplifier_lag"].value == pytest.approx(1200.0, rel=0.10)
    assert changes["k_s"].value / changes["k_s"].file_value == pytest.approx(1.05, rel=0.02)
    assert not result.update.partial and result.updated_axes[0].sensitivity.holds
    assert result.axes[0].measured.rpm == pytest.approx(3000.0)
    peak, _ = result.graded()["b1x"]
    assert peak.value == pytest.approx(true_peak(rpm=3000.0, **truth), rel=0.02)


@pytest.mark.slow
def test_plant_negative_stiffness_off_by_8_percent(tmp_path):
    """k_s 8% above the machine file's: found within 2% of the truth, alone."""
    result = identified(plant_record(tmp_path, "k_s", k_s_scale=1.08))
    changes = changed(result)
    assert set(changes) == {"k_s"}
    assert changes["k_s"].value / changes["k_s"].file_value == pytest.approx(1.08, rel=0.02)
    assert not result.update.partial


@pytest.mark.slow
def test_plant_as_the_file_says_changes_nothing(tmp_path):
    """The plant as the machine file describes it: no change counts, the explanation whole,
    and the test states what it would have found (a detectable k_s change under 1%)."""
    result = identified(plant_record(tmp_path, "null"))
    assert result.update.changes == []
    assert not result.update.partial
    assert "no change counts" in result.format()
    k_s = next(t for t in result.update.tests if t.name == "k_s")
    assert 0 < k_s.detectable < 0.01
    assert result.update.chi2_updated < result.update.chi2_limit


@pytest.mark.slow
def test_plant_amplifier_no_effect_describes_is_partial(tmp_path):
    """Two amplifier stages at 1.2 kHz: amplifier_lag explains part, and the verdict says
    that the explanation is partial."""
    result = identified(plant_record(tmp_path, "two_stages", amplifier_hz=1200.0, amplifier_stages=2))
    assert "amplifier_lag" in changed(result)
    assert result.update.partial
    assert "partial" in result.format()
    assert result.update.chi2_updated < result.update.chi2_file / 10     # but a large part


def test_point_mass_sensitivity_closed_form():
    """Sensors at the bearings and J_t = m z_b^2 (the bearings' coordinates decoupled, each a
    point mass m/2): S = 1 / (1 + K_t k_i C(s) / (m/2 s^2 - k_s)), C the PID of the machine
    file, against the model's injection response at the sensor."""
    raw = machine_values()
    z = raw["geometry"]["bearing2_z"]
    machine = Machine.load()
    for name, value in (("geometry.sensor1_z", -z), ("geometry.sensor2_z", z),
                        ("rotor.J_transverse", raw["rotor"]["mass"] * z ** 2)):
        machine = machine.with_value(name, value)
    c, amb = raw["controller"], raw["amb"]
    k_s = 4 * amb["magnet_gain"] * amb["bias_current"] ** 2 / amb["gap"] ** 3
    k_i = 4 * amb["magnet_gain"] * amb["bias_current"] / amb["gap"] ** 2
    f = np.geomspace(2.0, 3000.0, 60)
    s = 2j * math.pi * f
    C = c["amplifier_gain"] * c["gain"] * (1 + 1 / (c["reset_time"] * s)
                                           + c["prediction_time"] * s / (1 + c["derivative_time_constant"] * s))
    S = 1 / (1 + c["sensor_gain"] * k_i * C / (0.5 * raw["rotor"]["mass"] * s ** 2 - k_s))
    model = LinearModel(machine, build_effects(machine, []), 0.0, 0.0)
    for axis in range(4):
        assert np.allclose(injection_responses(model, f, axis, "v").sensitivity, S, rtol=1e-9, atol=1e-12)


def test_model_against_the_plant_with_lags():
    """The noiseless plant's responses with an amplifier and a delay against the model with
    amplifier_lag and delay: the same loop written twice, to the plant's integration error."""
    rng = np.random.default_rng(3)
    lines = plant_lines()
    signal = multisine(lines, 0.2, rng)
    t, probes, currents, columns = injection_record(FS, PERIOD * 3, {(0, "v"): signal}, settle=1.0,
                                                    amplifier_hz=1200.0, delay_s=1e-4)
    record = Result(t, {"x1": probes[0], "y1": probes[1], "x2": probes[2], "y2": probes[3],
                                    "speed_rpm": np.zeros(len(t)), "i_b1x": currents[0], "i_b1y": currents[1],
                                    "i_b2x": currents[2], "i_b2y": currents[3], **columns},
                                {"injection": {"signals": [{"column": "inj_b1x_v", "kind": "multisine",
                                                            "period_s": PERIOD, "lines_hz": lines.tolist()}]}})
    machine = Machine.load().with_effects({"amplifier_lag": {"bandwidth_hz": 1200.0}, "delay": {"delay_s": 1e-4}})
    measured = responses(record, machine["controller"]["sensor_gain"])[0]
    model = LinearModel(machine, build_effects(machine, ["amplifier_lag", "delay"]), 0.0, 0.0)
    expected = injection_responses(model, measured.f_hz, 0, "v")
    assert np.max(np.abs(measured.sensitivity - expected.sensitivity)) < 2e-4
    assert np.max(np.abs(measured.plant / expected.plant - 1)) < 2e-3


def test_injection_plan_signals():
    """A multisine's and a PRBS's RMS is the amplitude asked; two axes take disjoint lines on
    the period's grid; the sidecar's facts carry what identify reads back."""
    for kind in ("multisine", "prbs"):
        requests = [injection.InjectionRequest.parse(f"b1x:{kind}:0.1"), injection.InjectionRequest.parse(f"b2y:{kind}:0.5:a")]
        first, second = injection.plan(requests, fs=FS, duration=4.0).injections
        assert first.period_s == second.period_s and not set(first.lines_hz) & set(second.lines_hz)
    with pytest.raises(Exception, match="one kind"):
        injection.plan([injection.InjectionRequest.parse("b1x:multisine:0.1"),
                        injection.InjectionRequest.parse("b2y:prbs:0.5:a")], fs=FS, duration=4.0)
    for signal in (first, second):
        t = np.arange(int(round(signal.period_s * FS))) / FS
        assert np.sqrt(np.mean(signal.values(t) ** 2)) == pytest.approx(signal.amplitude, rel=1e-6)
        assert np.allclose(np.array(signal.lines_hz) * signal.period_s, np.round(np.array(signal.lines_hz) * signal.period_s))
    assert first.to_dict()["column"] == "inj_b1x_v" and second.to_dict()["column"] == "inj_b2y_a"
    assert first.kind == "prbs"
    for bad in ("b3x:multisine:0.1", "b1x:chirp:0.1", "b1x:multisine:-1", "b1x:multisine:0.1:q", "b1x:multisine"):
        with pytest.raises(Exception, match="--inject"):
            injection.InjectionRequest.parse(bad)


def test_daq_record_mapped_columns(tmp_path):
    """A DAQ's injection record: its own names mapped by --columns, no sidecar, the period
    given; the measured sensitivity held by the model (the plant as the file says)."""
    rng = np.random.default_rng(5)
    lines = plant_lines()
    t, probes, currents, columns = injection_record(FS, PERIOD * 4, {(0, "v"): multisine(lines, 0.2, rng)},
                                                    settle=1.0, noise_v=NOISE_V, noise_a=NOISE_A, rng=rng)
    path = tmp_path / "daq.csv"
    write_injection_csv(path, t, probes, currents, {"Excitation": columns["inj_b1x_v"]})
    out = tmp_path / "id.json"
    status = main(["identify", str(path), "--columns", "inj_b1x_v=Excitation", "--period", str(PERIOD),
                   "--json", str(out)])
    assert status == 0
    report = json.loads(out.read_text())
    axis = report["axes"][0]
    assert (axis["axis"], axis["at"], axis["method"], axis["lines"]) == ("b1x", "v", "periodic", len(lines))
    assert report["graded"]["b1x"]["from"].startswith("the model")
    assert report["update"] is None


@pytest.mark.slow
def test_twin_injection_run_graded_as_stability(tmp_path):
    """twin simulate --inject at rest, then twin identify: the record holds the signal and the
    currents; the model holds the measured lines; the graded peak within 1% of twin
    stability's; --apply writes nothing when no change counts."""
    record = tmp_path / "inj.csv.gz"
    assert main(["simulate", "--rpm", "0", "--inject", "b1x:multisine:0.1", "--fs", "10000", "--duration", "2.4",
                 "--settle", "0.5", "--noise-um", "0.05", "--out", str(record)]) == 0
    facts = json.loads(measurement.sidecar_path(record).read_text())
    assert facts["injection"]["signals"][0]["column"] == "inj_b1x_v"
    read = measurement.read(record, Machine.load())
    assert all(c in read for c in ("inj_b1x_v", "i_b1x", "i_b2y"))
    out, updated = tmp_path / "id.json", tmp_path / "updated.toml"
    rrd = tmp_path / "id.rrd"
    assert main(["identify", str(record), "--apply", str(updated), "--json", str(out), "--rrd", str(rrd)]) == 0
    report = json.loads(out.read_text())
    assert min(report["axes"][0]["coherence"]["x1"]) > 0.9
    rr_chunk = pytest.importorskip("rerun.chunk")
    paths = set(rr_chunk.RrdReader(str(rrd)).store().schema().entity_paths())
    assert {"/identify/b1x/S/magnitude_db/measured", "/identify/b1x/S/magnitude_db/model",
            "/identify/b1x/P/phase_deg/measured", "/identify/b1x/S/band_db/upper", "/identify/b1x/coherence/x1",
            "/identify/zones/A_B", "/identify/summary"} <= paths
    assert report["update"]["changes"] == [] and not report["update"]["partial"]
    assert not updated.exists()
    machine = Machine.load()
    peak = analyse(loop_model(machine, [], 0.0), 0.0, []).axes["b1x"].sensitivity_peak
    assert report["graded"]["b1x"]["value"] == pytest.approx(peak, rel=0.01)
    assert report["graded"]["b1x"]["zone"] == "A"


def test_simulate_refuses_a_record_too_short_to_average(tmp_path, capsys):
    status = main(["simulate", "--rpm", "0", "--inject", "b1x:multisine:0.1", "--duration", "1.0",
                   "--out", str(tmp_path / "short.csv")])
    assert status == 2
    assert "holds fewer than 3 to average" in capsys.readouterr().err


def test_rpm_zero_needs_an_injection(tmp_path, capsys):
    assert main(["simulate", "--rpm", "0", "--out", str(tmp_path / "rest.csv")]) == 2
    assert "above zero" in capsys.readouterr().err


@pytest.mark.slow
def test_all_four_axes_give_the_sensitivity_matrix(tmp_path):
    """Four plant records, each axis in turn on one grid: the measured 4x4 output sensitivity,
    its largest singular value's peak on the lines within 1% of the model's on the same lines,
    the model's own 5.29 at 33.8 Hz far above each axis' |S| peak of 2.885 (the rotor couples
    the planes: |S_b1x,b2x| is 2.5 there), and every line within 1% of the model's matrix."""
    from twin.analysis.identify.matrix import largest_singular_values, peak_on_lines
    machine = Machine.load()
    records = []
    for axis in range(4):
        rng = np.random.default_rng(10 + axis)
        signal = multisine(plant_lines(), 0.2, rng)
        t, probes, currents, columns = injection_record(FS, PERIOD * 4, {(axis, "v"): signal}, settle=0.5,
                                                        noise_v=NOISE_V, noise_a=NOISE_A, rng=rng)
        path = tmp_path / f"axis{axis}.csv"
        write_injection_csv(path, t, probes, currents, columns)
        records.append(measurement.read(path, machine))
    result = identify(records, machine, [], period_s=PERIOD)
    matrix = result.matrix
    assert matrix is not None and matrix.measured.shape == (len(plant_lines()), 4, 4)
    on_lines = peak_on_lines(matrix.f_hz, largest_singular_values(matrix.model))
    assert matrix.measured_peak.value == pytest.approx(on_lines.value, rel=0.01)
    assert matrix.model_peak.value == pytest.approx(5.292, rel=1e-3)      # the model's, on a dense grid
    assert all(matrix.model_peak.value > 1.5 * a.model_peak.value for a in result.axes)
    assert matrix.relative_error.max() < 0.01
    assert "S matrix" in result.format() and result.to_dict()["sensitivity_matrix"]["peak"]["value"] > 1


def test_axes_injected_at_once_leave_the_matrix_to_its_columns():
    """Disjoint grids (axes at once) or fewer than four axes: no matrix."""
    from twin.analysis.identify.matrix import measured_columns
    from twin.analysis.identify.measured import AxisResponses

    def column(axis, lines):
        n = len(lines)
        zeros = np.zeros((n, 4), complex)
        return AxisResponses("r", axis, "v", np.asarray(lines, float), zeros, zeros.real, None, None, 2,
                             "periodic", 0.0)
    shared = [10.0, 20.0, 40.0]
    assert measured_columns([column(a, shared) for a in range(4)]) is not None
    assert measured_columns([column(a, shared) for a in range(3)]) is None
    assert measured_columns([column(a, [10.0 + a, 20.0 + a, 40.0 + a]) for a in range(4)]) is None


@pytest.mark.slow
def test_twin_injection_at_speed_two_axes_at_once(tmp_path):
    """At 2304 rpm with the unbalance's 1X (tens of um) in the probes, b1x and b2y injected at
    once on disjoint grids: the rotation's lines subtracted and the signal's lines beside them
    left out, so the coherence stays high and the model holds both axes; nothing changes."""
    record = tmp_path / "speed.csv.gz"
    assert main(["simulate", "--rpm", "2304", "--inject", "b1x:multisine:0.1", "--inject", "b2y:multisine:0.1",
                 "--fs", "10000", "--duration", "2.4", "--settle", "0.5", "--noise-um", "0.05", "--seed", "2",
                 "--out", str(record)]) == 0
    machine = Machine.load()
    read = measurement.read(record, machine)
    read.meta["injection"] = measurement.read_sidecar(record, read)["injection"]
    result = identify([read], machine, [], fit=True)
    assert [a.measured.axis_name for a in result.axes] == ["b1x", "b2y"]
    assert not set(result.axes[0].measured.f_hz) & set(result.axes[1].measured.f_hz)
    for a in result.axes:
        assert a.measured.near_rotation > 0
        assert a.measured.coherence[:, a.measured.axis].min() > 0.9
        assert a.sensitivity.holds and a.plant.holds
    assert result.update.changes == [] and not result.update.partial
    peak = analyse(loop_model(machine, [], 2304.0), 2304.0, []).axes["b1x"].sensitivity_peak
    assert all(p.value == pytest.approx(peak, rel=0.01) for p, _ in result.graded().values())


def test_a_stepped_sine_fades_in_and_out_of_each_step():
    """Each step of a stepped sine starts and ends at zero (a switched sine at the mode kicked
    the rotor onto the backup bearings), holds the same cycles, and is at full amplitude
    between its fades."""
    signal = injection.plan([injection.InjectionRequest.parse("b1x:stepped:0.1")], fs=FS, duration=20.0,
                            points=10).injections[0]
    on, off = signal.windows()
    cycles = (off - np.maximum(on, 0.0)) * np.array(signal.lines_hz)
    assert np.allclose(cycles, cycles[0]) and cycles[0] >= injection.STEP_CYCLES_AT_LEAST
    for t_on, t_off, fade in list(zip(on, off, signal.fade_times()))[1:]:
        assert abs(signal.values(np.array([t_on]))[0]) < 1e-12             # from zero
        assert abs(signal.values(np.array([t_off - 1e-9]))[0]) < 1e-6      # to zero
        middle = np.linspace(t_on + fade, t_off - fade, 2000)
        assert np.max(np.abs(signal.values(middle))) == pytest.approx(0.1 * math.sqrt(2), rel=1e-3)


def test_injection_mistakes_are_refused_in_one_line(tmp_path, capsys):
    """A ramp with a test signal, a stepped sine too short to read, and a JSON that would
    write over the record's own sidecar."""
    cases = [(["simulate", "--rpm", "1000", "--rpm-end", "2000", "--inject", "b1x:multisine:0.1", "--duration", "4",
               "--out", str(tmp_path / "r.csv")], "one operating point"),
             (["simulate", "--rpm", "0", "--inject", "b1x:stepped:0.1", "--duration", "8",
               "--out", str(tmp_path / "s.csv")], "record at least 16.8 s")]
    for argv, says in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1
    record = tmp_path / "rec.csv"
    rng = np.random.default_rng(3)
    t, probes, currents, columns = injection_record(FS, PERIOD * 5, {(0, "v"): multisine(plant_lines(), 0.2, rng)},
                                                    settle=0.5)
    write_injection_csv(record, t, probes, currents, columns)
    assert main(["identify", str(record), "--period", str(PERIOD), "--json", str(tmp_path / "rec.json")]) == 2
    assert "sidecar of the input" in capsys.readouterr().err
    assert main(["identify", str(record), "--period", str(0.77)]) == 2      # not the signal's period
    assert "does not repeat every 0.77 s" in capsys.readouterr().err
    assert main(["identify", str(record)]) == 2                               # Welch: 2 s holds too few segments
    assert "needs 8 segments" in capsys.readouterr().err
    assert main(["ringing", str(record)]) == 2
    assert "twin identify reads it" in capsys.readouterr().err


def synthetic_record(kind: str, rng, noise_m=2e-7):
    """A record of a known response, x1 = G u with G(f) = 1e-4 m/V / (1 + j f / 100 Hz), the
    other probes noise alone, white probe noise of ``noise_m``: (the Result, G)."""
    fs, K_t = 4000.0, Machine.load()["controller"]["sensor_gain"]
    if kind == "stepped":
        signal = injection.plan([injection.InjectionRequest.parse("b1x:stepped:0.2")], fs=fs, duration=12.0,
                                band_hz=(20.0, 400.0), points=12).injections[0]
        duration = 12.0
    else:
        signal = injection.plan([injection.InjectionRequest.parse("b1x:multisine:0.2")], fs=fs, duration=4.0,
                                band_hz=(5.0, 1000.0), points=150).injections[0]
        duration = 3 * signal.period_s if kind == "periodic" else 40 * signal.period_s
    t = np.arange(int(round(duration * fs))) / fs
    gain = lambda f: 1e-4 / (1 + 1j * np.asarray(f) / 100.0)
    if kind == "welch":        # Welch's case: a broadband random signal, G applied to its whole transform
        f = np.fft.rfftfreq(len(t), 1 / fs)
        U = np.fft.rfft(rng.normal(0, 0.2, len(t))) * ((f >= 20.0) & (f <= 400.0))      # 20-400 Hz
        u, x1 = np.fft.irfft(U, len(t)), np.fft.irfft(gain(f) * U, len(t))
        channels = {"x1": x1 + rng.normal(0, noise_m, len(t)), "inj_b1x_v": u}
        channels.update({c: rng.normal(0, noise_m, len(t)) for c in ("y1", "x2", "y2")})
        return Result(t, {**channels, "speed_rpm": np.zeros(len(t))}, {}), lambda f: K_t * gain(f)
    x1 = np.zeros(len(t))
    on, off = signal.windows()
    for f, a, phi, t0, t1, fade in zip(signal.lines_hz, signal.line_amplitudes, signal.line_phases, on, off,
                                       signal.fade_times()):
        g = gain(f)
        live = (t >= t0) & (t < t1)
        env = np.array([injection.envelope(tt, t0, t1, fade) for tt in t[live]]) if fade else 1.0
        x1[live] += env * a * np.abs(g) * np.cos(2 * np.pi * f * t[live] + phi + np.angle(g))
    noise = lambda: rng.normal(0, noise_m, len(t))
    channels = {"x1": x1 + noise(), "y1": noise(), "x2": noise(), "y2": noise(), "speed_rpm": np.zeros(len(t)),
                "inj_b1x_v": signal.values(t)}
    facts = {"injection": {"signals": [signal.to_dict()]}} if kind != "welch" else {}
    return Result(t, channels, facts), lambda f: K_t * gain(f)


@pytest.mark.parametrize("kind", ["periodic", "stepped", "welch"])
def test_the_bands_cover_95_percent_and_chi2_has_its_mean(kind):
    """Against a known response, over many lines and twelve seeds: 95% of the lines within their
    band (within 2 points), each line's 2 |e|^2 / sigma^2 of mean 2 (within 10%), and a
    right model's chi2 within the limit the tests use (a false claim at most in 1 of 20).
    The stepped sine's four blocks a step overstate its error (coverage 97%, the terms'
    mean 1.2): held to be conservative, not exact."""
    from twin.analysis.quantiles import matched_chi2_isf
    inside, terms, over = [], [], 0
    seeds = range(12)
    level = 1e-3 if kind == "welch" else 0.05   # Welch's H1 keeps a bias of ~3% of the noise's power: 0.6 spreads
                                                # of the sum of its 390 bins, nothing at the tests' 1e-6
    for seed in seeds:
        record, G = synthetic_record(kind, np.random.default_rng(seed))
        m = responses(record, Machine.load()["controller"]["sensor_gain"])[0]
        e = np.abs(m.probes[:, 0] - G(m.f_hz))
        sigma = np.hypot(m.probes_se[:, 0] * math.sqrt(m.se_inflation), 0.0)
        inside.append(e <= m.band_factor * sigma)
        term = 2 * e ** 2 / sigma ** 2
        terms.append(term)
        over += term.sum() > matched_chi2_isf(level, 2 * len(term), len(term) * m.line_variance)
    coverage, mean = np.mean(np.concatenate(inside)), np.mean(np.concatenate(terms))
    if kind == "stepped":
        assert coverage >= 0.95 and mean <= 2.0
    else:
        assert coverage == pytest.approx(0.95, abs=0.02)
        assert mean == pytest.approx(2.0, rel=0.10)
    assert over <= 3          # 0.6 in 12 expected at the 5% limit (periodic, stepped)
