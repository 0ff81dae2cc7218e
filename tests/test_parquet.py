"""Measurement files in Parquet: the same Result as the CSV of the same numbers, the sidecar's
facts carried in the file, DAQ columns mapped as in a CSV, bad files refused with the same
named errors, and batch diagnose taking them."""
import csv
import json
import math

import numpy as np
import pytest

from twin.analysis import measurement, parquet
from twin.analysis.measurement import Layout, MeasurementError
from twin.cli.main import main
from twin.core.result import Result, keyphasor_from_angle

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")


def record(n=10000, fs=5000.0, rpm=3000.0, currents=True, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    th = 0.4 + rpm * math.pi / 30 * t
    ch = {"x1": 2e-5 * np.cos(th) + 3e-6, "y1": 2e-5 * np.sin(th), "x2": 1e-5 * np.cos(th - 0.2),
          "y2": 1e-5 * np.sin(th - 0.2) - 2e-6, "speed_rpm": np.full(n, rpm), "slip_hz": np.full(n, 0.25),
          "keyphasor": keyphasor_from_angle(th), "theta": th}
    for c in ("x1", "y1", "x2", "y2"):
        ch[c] = ch[c] + rng.normal(0, 3e-7, n)
    if currents:
        ch.update({c: rng.normal(0, 1, n) for c in measurement.EXTRA_COLUMNS})
    return Result(t, ch, {})


def as_read_from_csv(res, tmp_path) -> Result:
    """The result with the CSV's digits (written and parsed back as numbers, not checked)."""
    p = tmp_path / "digits.csv"
    measurement.write(res, p)
    names = open(p).readline().strip().split(",")
    arr = np.loadtxt(p, delimiter=",", skiprows=1)
    ch = {c: arr[:, k] for k, c in enumerate(names)}
    return Result(ch["t"], ch, {})


def same_result(a: Result, b: Result):
    assert sorted(a.channels) == sorted(b.channels)
    for c in a.channels:
        assert a[c].dtype == b[c].dtype and np.array_equal(a[c], b[c]), c
    assert np.array_equal(a.t, b.t)
    skip = {"source", "sidecar"}
    assert {k: v for k, v in a.meta.items() if k not in skip} == {k: v for k, v in b.meta.items() if k not in skip}


@pytest.mark.parametrize("currents", [True, False])
def test_a_parquet_file_reads_as_the_csv_of_the_same_numbers(tmp_path, machine, currents):
    res = as_read_from_csv(record(currents=currents), tmp_path)
    measurement.write(res, tmp_path / "m.csv.gz")
    measurement.write(res, tmp_path / "m.parquet")
    same_result(measurement.read(tmp_path / "m.parquet", machine), measurement.read(tmp_path / "m.csv.gz", machine))


def test_the_file_is_typed_with_units_and_carries_the_sidecar(tmp_path, machine):
    facts = {"description": "a test", "sampling_hz": 5000.0, "seed": 3}
    path = tmp_path / "m.parquet"
    measurement.write(record(), path, sidecar=facts)
    schema = pq.read_schema(path)
    assert schema.names == [*measurement.COLUMNS, *measurement.EXTRA_COLUMNS]
    assert schema.field("keyphasor").type == pa.int8() and schema.field("x1").type == pa.float64()
    assert {f.name: f.metadata[b"unit"].decode() for f in schema}["x1"] == "m"
    assert json.loads(pq.ParquetFile(path).metadata.metadata[b"twin.sidecar"]) == facts
    assert json.loads((tmp_path / "m.json").read_text()) == facts          # and beside it, as for a CSV
    res = measurement.read(path, machine)
    assert res.meta["sidecar"] == facts and len(res) == 10000


def test_a_record_written_again_is_the_same_bytes(tmp_path):
    for name in ("a.parquet", "b.parquet"):
        measurement.write(record(), tmp_path / name, sidecar={"seed": 1})
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()


def daq_table(res, units="um"):
    """A DAQ's Parquet file: its own names, displacements in um, no time column, no units on t."""
    scale = {"um": 1e6, "mm": 1e3}[units]
    cols = {"CH1": res["x1"] * scale, "CH2": res["y1"] * scale, "CH3": res["x2"] * scale, "CH4": res["y2"] * scale,
            "RPM": res["speed_rpm"], "SLIP": res["slip_hz"], "KP": res["keyphasor"].astype(np.int8)}
    fields = [pa.field(k, pa.from_numpy_dtype(v.dtype), metadata={"unit": units} if k.startswith("CH") else None)
              for k, v in cols.items()]
    return pa.table(cols, schema=pa.schema(fields))


def test_daq_columns_map_as_in_a_csv(tmp_path, machine):
    res = as_read_from_csv(record(currents=False), tmp_path)
    pq.write_table(daq_table(res), tmp_path / "daq.parquet")
    layout = Layout(columns=Layout.parse_columns("x1=CH1,y1=CH2,x2=CH3,y2=CH4,speed_rpm=RPM,slip_hz=SLIP,keyphasor=KP"),
                    fs=5000.0)
    got = measurement.read(tmp_path / "daq.parquet", machine, layout=layout)
    want = measurement.read(tmp_path / "digits.csv", machine)
    for c in ("x1", "y1", "x2", "y2", "theta", "keyphasor"):
        np.testing.assert_allclose(got[c], want[c], rtol=1e-12, atol=1e-18)
    assert got.meta["columns"]["x1"] == "CH1" and got.meta["time_from"] == "--fs 5000 Hz"
    with pytest.raises(MeasurementError, match="field metadata, column 'CH1' \\(x1\\): the units row says um, "
                                               "--units says mm"):
        measurement.read(tmp_path / "daq.parquet", machine, layout=Layout(columns=layout.columns, fs=5000.0,
                                                                           units="mm"))


def bad(tmp_path, name, **change):
    """A Parquet file of a record with some columns changed (None: dropped)."""
    res = record(currents=False, n=2000)
    cols = {c: (res.t if c == "t" else res[c]) for c in measurement.COLUMNS}
    for k, v in change.items():
        if v is None:
            cols.pop(k)
        else:
            cols[k] = v
    p = tmp_path / name
    pq.write_table(pa.table(cols), p)
    return p


def test_bad_files_give_the_named_errors(tmp_path, machine):
    n = 2000
    with pytest.raises(MeasurementError, match="columns: missing required column 'x2'"):
        measurement.read(bad(tmp_path, "a.parquet", x2=None))
    gap = np.zeros(n)
    gap[41] = np.nan
    with pytest.raises(MeasurementError, match=r"row 42, column 'y1': nan is not a finite number; use --allow-gaps"):
        measurement.read(bad(tmp_path, "b.parquet", y1=gap))
    t = np.arange(n) / 5000.0
    t[7] = t[6]
    with pytest.raises(MeasurementError, match=r"row 8, column 't': time 0.0012 s does not increase"):
        measurement.read(bad(tmp_path, "c.parquet", t=t))
    with pytest.raises(MeasurementError, match="column 'x1': string values are not numbers"):
        measurement.read(bad(tmp_path, "d.parquet", x1=np.array(["a"] * n)))
    with pytest.raises(MeasurementError, match="row 1, column 'x1': 0.01 is larger than the bearing gap"):
        measurement.read(bad(tmp_path, "e.parquet", x1=np.full(n, 1e-2)))
    (tmp_path / "f.parquet").write_bytes(b"PAR1 this is not one")
    with pytest.raises(MeasurementError, match="f.parquet: not a Parquet file"):
        measurement.read(tmp_path / "f.parquet")
    with pytest.raises(MeasurementError, match="cannot read"):
        measurement.read(tmp_path / "none.parquet")
    assert parquet.is_parquet(tmp_path / "a.parquet")


def test_simulate_writes_parquet_as_it_streams_and_as_it_keeps(tmp_path):
    args = ["simulate", "--rpm", "2000", "--duration", "1", "--settle", "0.1", "--noise-um", "0.3", "--seed", "2"]
    assert main([*args, "--out", str(tmp_path / "s.parquet")]) == 0
    assert main([*args, "--out", str(tmp_path / "k.parquet"), "--rrd", str(tmp_path / "k.rrd")]) == 0   # kept
    assert (tmp_path / "s.parquet").read_bytes()[4:] and pq.read_table(tmp_path / "s.parquet").equals(
        pq.read_table(tmp_path / "k.parquet"))
    assert json.loads(pq.ParquetFile(tmp_path / "s.parquet").metadata.metadata[b"twin.sidecar"])["seed"] == 2


def test_batch_diagnose_takes_parquet(tmp_path):
    d = tmp_path / "in"
    assert main(["simulate", "--rpm", "2300", "--duration", "1.5", "--settle", "0.3", "--noise-um", "0.3",
                 "--out", str(d / "r.parquet")]) == 0
    (d / "r.json").unlink()
    out = tmp_path / "rows.csv"
    assert main(["batch", "diagnose", str(d), "--out", str(out), "--jobs", "1"]) == 0
    rows = list(csv.DictReader(open(out, newline="")))
    assert [r["file"].rsplit("/", 1)[-1] for r in rows] == ["r.parquet"] and rows[0]["error"] == ""
