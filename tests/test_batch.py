"""Batch diagnosis and sweeps: the same rows serially, on local processes and on Dask."""
import csv
import gzip

import pytest

from twin.batch import run as batch
from twin.analysis import measurement
from twin.cli.main import main
from twin.sim.sensors import add_sensor_errors
from twin.sim.engine import Options, simulate

HIDDEN = {"anisotropy": {"delta1": 0.08, "delta2": -0.05}}


@pytest.fixture(scope="module")
def folder(tmp_path_factory, machine_module):
    """Four small records: two plain, one with hidden anisotropy, one corrupt."""
    d = tmp_path_factory.mktemp("batch")
    for k, (rpm, hidden) in enumerate([(2100, False), (2350, True), (2900, False)]):
        m = machine_module.with_effects(HIDDEN) if hidden else machine_module
        res = simulate(m, ["anisotropy"] if hidden else [], rpm=rpm, duration=1.5, settle=0.3,
                       options=Options(progress=False))
        measurement.write(add_sensor_errors(res, 0.3, 2.0, k), d / f"rec_{k}.csv.gz")
    (d / "rec_9.csv.gz").write_bytes(gzip.compress(b"t,x1,y1\n0.0,1e-6\n"))   # corrupt
    return d


@pytest.fixture(scope="module")
def machine_module():
    from twin.core.machine import Machine
    return Machine.reference()


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def serial(folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "results.csv"
    assert main(["batch", "diagnose", str(folder), "--out", str(out), "--jobs", "1"]) == 2   # rec_9 failed
    return rows_of(out)


def test_serial_rows_name_the_hidden_effect_and_the_corrupt_file(serial):
    assert [r["file"].rsplit("/", 1)[-1] for r in serial] == [f"rec_{k}.csv.gz" for k in (0, 1, 2, 9)]
    by = {r["file"].rsplit("/", 1)[-1]: r for r in serial}
    for k in (1,):
        assert by[f"rec_{k}.csv.gz"]["verdict"] == "anisotropy"
        assert float(by[f"rec_{k}.csv.gz"]["nrmse_after"]) < float(by[f"rec_{k}.csv.gz"]["nrmse_before"]) / 3
    for k in (0, 2):
        assert by[f"rec_{k}.csv.gz"]["verdict"] == "" and by[f"rec_{k}.csv.gz"]["error"] == ""
    bad = by["rec_9.csv.gz"]
    assert "missing required column" in bad["error"] and bad["verdict"] == "" and bad["params"] == ""


def test_local_processes_give_the_serial_rows(folder, serial, tmp_path):
    out = tmp_path / "pool.csv"
    assert main(["batch", "diagnose", str(folder / "*.csv.gz"), "--out", str(out), "--jobs", "2"]) == 2
    assert [{k: v for k, v in r.items() if k != "file"} for r in rows_of(out)] == \
        [{k: v for k, v in r.items() if k != "file"} for r in serial]


@pytest.mark.slow
def test_a_dask_cluster_on_loopback_gives_the_serial_rows(folder, serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask.csv"
        assert main(["batch", "diagnose", str(folder), "--out", str(out),
                     "--scheduler", cluster.scheduler_address]) == 2
    assert rows_of(out) == serial


def test_resume_skips_the_rows_already_done(folder, serial, tmp_path, monkeypatch):
    out = tmp_path / "resumed.csv"
    # a run stopped part way: two whole rows and a line cut short
    with open(out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(batch.DIAGNOSE_COLUMNS)
        for r in (serial[3], serial[0]):
            w.writerow([r[c] for c in batch.DIAGNOSE_COLUMNS])
        f.write(serial[1]["file"] + ",aniso")
    calls = []
    real = batch.diagnose_task
    monkeypatch.setattr(batch, "diagnose_task", lambda path, *a: calls.append(path) or real(path, *a))
    assert main(["batch", "diagnose", str(folder), "--out", str(out), "--jobs", "1", "--resume"]) == 2
    assert sorted(calls) == sorted(serial[k]["file"] for k in (1, 2))
    assert rows_of(out) == serial


def test_sweep_writes_measurement_files_and_an_index(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('rpm = [2000, 2500]\nduration = 0.4\nsettle = 0.1\neffects = ["ump"]\n'
                     '[set]\n"ump.scale" = [1.0, 1.5]\n')
    outs = {}
    for jobs in ("1", "2"):
        d = tmp_path / f"runs{jobs}"
        assert main(["batch", "simulate", str(sweep), "--out", str(d), "--jobs", jobs]) == 0
        outs[jobs] = d
    index = rows_of(outs["1"] / "index.csv")
    assert [(r["rpm"], r["params"], r["error"]) for r in index] == [
        ("2000", '{"ump.scale": 1.0}', ""), ("2000", '{"ump.scale": 1.5}', ""),
        ("2500", '{"ump.scale": 1.0}', ""), ("2500", '{"ump.scale": 1.5}', "")]
    for r in index:
        name = r["file"].rsplit("/", 1)[-1]
        assert (outs["1"] / name).read_bytes() == (outs["2"] / name).read_bytes()
        assert len(measurement.read(outs["1"] / name)) == 2000
    assert batch.measurement_files(str(outs["1"])) == [str(outs["1"] / f"run_{k:04d}.csv.gz") for k in range(4)]


def test_bad_sweeps_and_empty_folders_are_refused(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("rpm = 2000\n")
    assert main(["batch", "simulate", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "rpm must be a list" in capsys.readouterr().err
    assert main(["batch", "diagnose", str(tmp_path / "nothing*"), "--out", str(tmp_path / "r.csv")]) == 2
    assert "no measurement files" in capsys.readouterr().err


def dies_on_bad(path, *rest):
    """A task whose worker process dies on one file (as a crash in native code would)."""
    import os
    if "bad" in path:
        os._exit(3)
    return {"file": path, "verdict": "", "nrmse_before": "1", "nrmse_after": "1", "params": "{}", "error": ""}


def test_a_worker_that_dies_fails_only_its_own_row():
    tasks = [(f"f{k}.csv", None, [], None) for k in range(3)] + [("bad.csv", None, [], None)] + \
            [(f"g{k}.csv", None, [], None) for k in range(2)]
    rows = batch.run_tasks(dies_on_bad, tasks, jobs=2)
    assert [r["file"] for r in rows] == [t[0] for t in tasks]
    assert [bool(r["error"]) for r in rows] == [False, False, False, True, False, False]
    assert "worker process died" in rows[3]["error"]


def test_each_files_recording_is_kept(folder, tmp_path):
    rrd = tmp_path / "rrd"
    assert main(["batch", "diagnose", str(folder / "rec_[01].csv.gz"), "--out", str(tmp_path / "r.csv"),
                 "--jobs", "1", "--rrd-dir", str(rrd)]) == 0
    assert sorted(p.name for p in rrd.iterdir()) == ["rec_0.rrd", "rec_1.rrd"]


def test_an_unreachable_scheduler_is_refused_in_one_line(folder, tmp_path, capsys):
    dask = pytest.importorskip("dask")
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        rc = main(["batch", "diagnose", str(folder), "--out", str(tmp_path / "r.csv"),
                   "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err
