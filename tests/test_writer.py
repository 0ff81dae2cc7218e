"""The measurement file's writer: printf's digits from numpy in bulk (twin.core.number_text),
and the same bytes every time a run is written again."""
import numpy as np
import pytest

from twin.analysis import measurement
from twin.core import number_text
from twin.core.result import Result, keyphasor_from_angle

RNG = np.random.default_rng(7)
AWKWARD = np.array([0.0, -0.0, 1.0, -1.0, 0.5, 2.5, 9.9999995, 9.99999949, 0.125, 2.5e-7, 1e-99, -1e-300,
                    1e99, 123456785.0, 999999.5, 1e22, 4.35e-6, 2000.0, 0.0625])
SAMPLES = {"microns": RNG.normal(0, 1e-5, 20000), "wide": RNG.normal(0, 1, 20000) * 10.0 ** RNG.integers(-25, 25, 20000),
           "ties": np.round(RNG.normal(0, 100, 20000), 3) + 0.0005, "times": np.arange(20000) / 5000.0,
           "awkward": AWKWARD}


def python_text(values, spec):
    return [spec % v for v in values.tolist()]


@pytest.mark.parametrize("name", SAMPLES)
@pytest.mark.parametrize("spec, bulk", [("%.6e", lambda v: number_text.scientific(v, 6)),
                                        ("%.3e", lambda v: number_text.scientific(v, 3)),
                                        ("%.6f", lambda v: number_text.fixed(v, 6)),
                                        ("%.3f", lambda v: number_text.fixed(v, 3)),
                                        ("%.4f", lambda v: number_text.fixed(v, 4)),
                                        ("%d", number_text.integer)])
def test_bulk_numbers_are_printfs(name, spec, bulk):
    values = SAMPLES[name]
    assert number_text.rows([bulk(values)]).decode().splitlines() == python_text(values, spec)


def test_a_column_that_is_not_finite_is_printfs_too():
    v = np.array([np.nan, 1.5, -np.inf, np.inf])
    assert number_text.rows([number_text.scientific(v, 6), number_text.fixed(v, 3)]).decode().splitlines() == \
        [f"{a},{b}" for a, b in zip(python_text(v, "%.6e"), python_text(v, "%.3f"))]


def record(n=12000, fs=5000.0, currents=True):
    t = 1.5 + np.arange(n) / fs
    th = 2 * np.pi * 40 * t
    ch = {c: RNG.normal(0, 2e-5, n) for c in ("x1", "y1", "x2", "y2")}
    ch.update(speed_rpm=np.full(n, 2400.0) + RNG.normal(0, 0.01, n), slip_hz=RNG.normal(0.2, 0.05, n),
              keyphasor=keyphasor_from_angle(th), theta=th)
    if currents:
        ch.update({c: RNG.normal(0, 1, n) for c in measurement.EXTRA_COLUMNS})
    return Result(t, ch, {})


def per_row_csv(res: Result) -> bytes:
    """The format's CSV as the writer made it before, a row at a time."""
    extra = [c for c in measurement.EXTRA_COLUMNS if c in res]
    fmt = "%.6f,%.6e,%.6e,%.6e,%.6e,%.3f,%.4f,%d" + ",%.6e" * len(extra) + "\n"
    lines = [",".join([*measurement.COLUMNS, *extra]) + "\n"]
    for i in range(len(res)):
        lines.append(fmt % (res.t[i] - res.t[0], *(res[c][i] for c in ("x1", "y1", "x2", "y2")), res["speed_rpm"][i],
                            res["slip_hz"][i], int(res["keyphasor"][i]), *(res[c][i] for c in extra)))
    return "".join(lines).encode()


@pytest.mark.parametrize("currents", [True, False])
def test_the_csv_has_the_per_row_writers_digits(currents):
    res = record(currents=currents)
    assert measurement.to_csv_bytes(res) == per_row_csv(res)


def test_a_record_written_again_is_the_same_bytes(tmp_path):
    res = record()
    for name in ("a.csv.gz", "b.csv.gz", "a.csv"):
        measurement.write(res, tmp_path / name)
    assert (tmp_path / "a.csv.gz").read_bytes() == (tmp_path / "b.csv.gz").read_bytes()
    import gzip
    assert gzip.decompress((tmp_path / "a.csv.gz").read_bytes()) == (tmp_path / "a.csv").read_bytes()


def test_a_simulated_run_written_again_is_the_same_bytes(tmp_path):
    from twin.cli.main import main

    outs = [tmp_path / f"run{k}.csv.gz" for k in range(2)]
    for out in outs:
        assert main(["simulate", "--rpm", "2000", "--duration", "4.5", "--settle", "0.1", "--noise-um", "0.3",
                     "--seed", "3", "--out", str(out)]) == 0
    assert outs[0].read_bytes() == outs[1].read_bytes()
    assert len(measurement.read(outs[0])) == 22500
