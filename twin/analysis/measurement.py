"""Measurement files (docs/measurement-format.md): read, check, write.

Reading rebuilds the rotor angle from the keyphasor by a regression over all
pulses, or, when the speed wanders beyond what that regression can follow, by a smoothing
spline through every crossing (``rotor_angle``). A pulse marks the first sample at or
after the mark passes the x probes, so each crossing lies on average half a sample
before its pulse. Probe offsets (each
channel's mean) are removed and kept in ``meta["probe_offsets_m"]``.

DAQ files are read as they come (``Layout``): the file's own column names mapped to the
format's, displacements in um, mm, mil or m, no time column (the sampling rate given), tab,
semicolon, comma or whitespace delimiters (a semicolon or tab file may use decimal commas),
comment lines (#, %, //) and an Excel ``sep=`` line before the header, a row of units under
it, a keyphasor recorded as an analogue once-per-revolution voltage (its threshold
crossings are found here), and no speed column when the keyphasor is there (the speed then
follows from the pulses). Rows in messages are the file's line numbers; columns are named
as the file names them. Unknown extra columns are ignored.
"""
from __future__ import annotations

import gzip
import io
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.analysis import parquet
from twin.analysis.quantiles import f_isf
from twin.core import number_text
from twin.core.errors import MeasurementError, UsageError
from twin.core.files import atomic_file, atomic_write, atomic_write_bytes  # noqa: F401  (the writers' home)
from twin.core.result import CURRENTS, DISPLACEMENTS, INJECTIONS, Result

REQUIRED = ("t", *DISPLACEMENTS, "speed_rpm")
OPTIONAL = ("slip_hz", "keyphasor")
COLUMNS = REQUIRED + OPTIONAL
#: extra columns a result may carry, written after the format's own: the coil currents, A
#: (read when a file has all four), and an injection record's test signals (each read when
#: the file has it)
EXTRA_COLUMNS = CURRENTS + INJECTIONS
GAP_WITHOUT_MACHINE = 0.75e-3   # m, the bearing gap displacements are checked against when no machine is given
UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "mil": 25.4e-6}          # displacement units, m each
UNIT_NAMES = {"m": "m", "mm": "mm", "um": "um", "µm": "um", "μm": "um", "micron": "um", "microns": "um",
              "mil": "mil", "mils": "mil"}                              # as a units row may spell them
OTHER_UNITS = {"t": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6},    # a units row's time and speed units
               "speed_rpm": {"rpm": 1.0, "1/min": 1.0, "min-1": 1.0, "hz": 60.0, "rps": 60.0, "1/s": 60.0}}
COMMENTS = ("#", "%", "//")
KEYPHASOR_HYSTERESIS = 0.1   # of the keyphasor's range: a crossing counts once the signal was this far back


@dataclass(frozen=True)
class Layout:
    """How a DAQ file differs from the format. ``columns``: the format's name -> the file's
    (``x1=CH1``); ``units``: the displacement unit (um, mm, mil, m; default m, or what a
    units row under the header says); ``fs``: the sampling rate, Hz, of a file without a
    time column; ``keyphasor_level``: the threshold, V, of an analogue keyphasor (default:
    mid-level between its lowest and highest value)."""
    columns: dict[str, str] = field(default_factory=dict)
    units: str | None = None
    fs: float | None = None
    keyphasor_level: float | None = None

    def __post_init__(self):
        for ours, theirs in self.columns.items():
            if ours not in COLUMNS + EXTRA_COLUMNS:
                raise UsageError(f"--columns {ours}={theirs}: {ours!r} is not a column of the format; "
                                 f"map {', '.join(COLUMNS)}, the currents {', '.join(CURRENTS)} or an "
                                 f"injection inj_<axis>_v, inj_<axis>_a")
        taken = list(self.columns.values())
        for theirs in taken:
            if not theirs or taken.count(theirs) > 1:
                raise UsageError(f"--columns: the file's column {theirs!r} is given "
                                 + ("no name" if not theirs else "for more than one of ours"))
        if self.units is not None and self.units not in UNITS:
            raise UsageError(f"--units {self.units}: expected one of {', '.join(UNITS)}")
        if self.fs is not None and not (math.isfinite(self.fs) and self.fs > 0):
            raise UsageError(f"--fs {self.fs:g}: the sampling rate must be above zero")
        if self.keyphasor_level is not None and not math.isfinite(self.keyphasor_level):
            raise UsageError("--keyphasor-level must be a number of volts")

    @staticmethod
    def parse_columns(text: str | None) -> dict[str, str]:
        """``x1=CH1,y1=CH2,...`` as {ours: theirs}."""
        out = {}
        for item in (text or "").split(","):
            if not item.strip():
                continue
            ours, sep, theirs = item.partition("=")
            if not sep:
                raise UsageError(f"--columns {item!r}: expected OURS=THEIRS, such as x1=CH1")
            if ours.strip() in out:
                raise UsageError(f"--columns: {ours.strip()!r} is given twice")
            out[ours.strip()] = theirs.strip()
        return out

    def file_name(self, ours: str) -> str:
        return self.columns.get(ours, ours)


CHUNK_BYTES = 1 << 22   # text read and parsed at a time (~30000 rows): the file is never held whole


class _Lines:
    """A measurement file's text lines as a stream (gzip when it starts as one or its name
    ends in .gz), decoded as UTF-8 (a BOM dropped), numbered as the file's lines from 1. A
    bad gzip stream or a byte that is not UTF-8 is a MeasurementError wherever it lies
    (``check_rest``: a fault later in the file comes before a complaint about its text)."""

    def __init__(self, path: Path):
        self.path, self.number = path, 0
        try:
            raw = open(path, "rb")
        except OSError as e:
            raise MeasurementError(f"{path}: cannot read ({e.strerror})") from None
        self.gz = raw.read(2) == b"\x1f\x8b" or path.suffix == ".gz"
        raw.seek(0)
        self.text = io.TextIOWrapper(gzip.GzipFile(fileobj=raw, mode="rb") if self.gz else raw,
                                     encoding="utf-8-sig", newline=None)

    def _read(self, how):
        try:
            return how()
        except UnicodeDecodeError:
            raise MeasurementError(f"{self.path}: not a text file (byte {_bad_byte(self.path, self.gz)} is not "
                                   f"UTF-8)") from None
        except (OSError, EOFError, zlib.error) as e:
            if not self.gz:
                raise MeasurementError(f"{self.path}: cannot read ({e})") from None
            raise MeasurementError(f"{self.path}: bad gzip stream ({e})") from None

    def line(self) -> tuple[int, str] | None:
        """The next line that is neither blank nor a comment, with its number; None at the end."""
        while True:
            ln = self._read(self.text.readline)
            if not ln:
                return None
            self.number += 1
            if ln.strip() and not ln.lstrip().startswith(COMMENTS):
                return self.number, ln.rstrip("\r\n")

    def batch(self) -> list[str]:
        """The next lines (about CHUNK_BYTES of text), as they are; [] at the end."""
        lines = self._read(lambda: self.text.readlines(CHUNK_BYTES))
        return lines

    def check_rest(self) -> None:
        """Read to the end: raise the stream's fault (bad gzip, not UTF-8) if it has one."""
        while self._read(lambda: self.text.read(CHUNK_BYTES)):
            pass

    def close(self) -> None:
        self.text.close()


def _bad_byte(path: Path, gz: bool) -> int:
    """The offset in the (decompressed) file of its first byte that is not UTF-8."""
    import codecs
    decoder, at = codecs.getincrementaldecoder("utf-8-sig")(), 0
    with (gzip.open if gz else open)(path, "rb") as f:
        while chunk := f.read(CHUNK_BYTES):
            held = len(decoder.getstate()[0])     # the bytes of a character split by the last chunk
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as e:
                return at - held + e.start
            at += len(chunk)
    return at


def read(path, machine=None, allow_gaps: bool = False, layout: Layout | None = None) -> Result:
    """Read and check a measurement file; return a Result with ``theta`` rebuilt.
    ``layout``: how a DAQ file differs from the format (its names, units, rate)."""
    path = Path(path)
    layout = layout or Layout()
    table, channels = (_read_parquet if parquet.is_parquet(path) else _read_text)(path, layout)
    columns = list(table.used)
    _check_finite(path, table, channels, columns, allow_gaps)
    meta = {"source": str(path), "masked_samples": 0,
            "columns": {c: table.name(c) for c in columns if c not in EXTRA_COLUMNS}}
    t = _time(path, table, channels, meta)
    _check_displacements(path, table, channels, machine["amb"]["gap"] if machine is not None else GAP_WITHOUT_MACHINE)
    keyphasor = _keyphasor(path, table, channels, meta) if "keyphasor" in channels else None
    if "speed_rpm" in channels:
        _check_speed(path, table, channels["speed_rpm"], at_rest=any(c in channels for c in INJECTIONS))
        speed = channels["speed_rpm"]
        meta["speed_from"] = "speed column"
    else:
        speed = None
        meta["speed_from"] = "keyphasor pulses"
    kept = np.all([np.isfinite(channels[c]) for c in DISPLACEMENTS], axis=0)   # samples without a dropout
    meta["masked_samples"] = sum(int((~np.isfinite(channels[c])).sum()) for c in DISPLACEMENTS) if allow_gaps else 0
    meta["probe_offsets_m"] = _remove_offsets(channels, allow_gaps)
    fit = {}
    if speed is not None and not np.any(speed):        # levitated at rest: the rotor does not turn
        channels["theta"], meta["angle_from"], fit["angle_fit"] = np.zeros(len(t)), "at rest", "none (at rest)"
    else:
        channels["theta"], meta["angle_from"] = rotor_angle(t, speed, keyphasor, details=fit)
    meta["angle_fit"] = fit["angle_fit"]
    if "angle_terms" in fit:
        meta["angle_terms"] = fit["angle_terms"]
    if speed is None:      # the speed the angle through the pulses gives
        channels["speed_rpm"] = np.gradient(channels["theta"], t) * 30 / math.pi
    channels["slip_hz"], meta["slip_from"] = _slip(path, channels, machine)
    if keyphasor is not None:
        channels["keyphasor"] = keyphasor.astype(np.int8)
    channels["t"] = t
    t0 = float(t[0])
    res = Result(t - t0 if t0 else t, channels, meta)     # a record from 0 shares its times
    res.meta["t0"] = t0
    if allow_gaps:
        res.meta["mask"] = kept
    if getattr(table, "facts", None) is not None:
        res.meta["sidecar"] = table.facts
    return res


def _read_text(path: Path, layout: Layout):
    """(the file's _Table, its used columns' numbers) of a text file."""
    lines = _Lines(path)
    try:
        table = _Table(path, lines, layout)
        return table, _parse(path, table, lines)
    except MeasurementError:
        lines.check_rest()      # a bad stream is the file's fault, whatever its text says before it
        raise
    finally:
        lines.close()


def _read_parquet(path: Path, layout: Layout):
    """(the file's _ParquetTable, its used columns' numbers) of a Parquet file."""
    f, found = parquet.open_file(path)
    table = _ParquetTable(path, found, layout)
    lenient = {"t"} if layout.fs else set()
    numbers = parquet.read_columns(path, f, [table.name(c) for c in table.used], table.label_of_file,
                                   {table.name(c) for c in lenient if c in table.used})
    return table, {c: numbers[table.name(c)] for c in table.used}


class _Rows:
    """What a file's table tells the checks: its columns by the format's names and the file's
    (``name``, ``label``), and the file's number of each sample row (``row``)."""
    layout: Layout
    line_numbers: np.ndarray

    @property
    def n_rows(self) -> int:
        return len(self.line_numbers)

    def name(self, ours: str) -> str:
        return self.layout.file_name(ours)

    def label(self, ours: str) -> str:
        """The column as a message names it: the file's name, and ours when they differ."""
        theirs = self.name(ours)
        return repr(theirs) if theirs == ours else f"{theirs!r} ({ours})"

    def row(self, i: int) -> int:
        """The file's number of sample row i."""
        return int(self.line_numbers[i])


class _ParquetTable(_Rows):
    """A Parquet file's columns (its schema's names), their units (field metadata), its rows
    numbered from 1 (the first sample), and the sidecar's facts of its metadata (``facts``)."""

    def __init__(self, path, found, layout: Layout):
        self.layout, self.header, self.facts = layout, found.header, found.facts
        self.units_place = "field metadata"
        self.used = _used_columns(f"{path}: columns", self.header, layout)
        if not found.rows:
            raise MeasurementError(f"{path}: no samples")
        self.line_numbers = np.arange(1, found.rows + 1)
        self._units = found.units

    def unit(self, ours: str) -> str | None:
        """The unit a column's field metadata gives (lower case), or None."""
        return self._units.get(self.name(ours))

    def label_of_file(self, theirs: str) -> str:
        ours = next((c for c in self.used if self.name(c) == theirs), theirs)
        return self.label(ours)


class _Table(_Rows):
    """The file's header (names), an optional row of units under it, and where its sample
    rows begin, read from the head of its lines; the delimiter and decimal mark found from
    the header and the first row; ``used``: the format's columns present, by their index,
    then the coil currents (EXTRA_COLUMNS) when the file has all of them. The sample rows
    are read after, in chunks (``rows``), and their line numbers kept (``row``)."""

    def __init__(self, path, lines: _Lines, layout: Layout):
        self.layout = layout
        head = lines.line()
        self.delimiter = None
        if head is not None and head[1].strip().lower().startswith("sep="):    # Excel's delimiter hint
            self.delimiter = head[1].strip()[4:5] or ","
            head = lines.line()
        if head is None:
            raise MeasurementError(f"{path}: empty file, expected a header row {','.join(REQUIRED)}")
        self.header_line, header = head
        if self.delimiter is None:
            self.delimiter = _delimiter(header)
        self.header = [h.strip().strip('"').strip("'").strip() for h in self._split(header)]
        first = lines.line()
        self.units_row = None
        if first is not None and not any(_is_number(f.replace(",", ".")) for f in self._split(first[1])):
            self.units_line, row = first
            self.units_place = f"row {self.units_line}"
            self.units_row = [u.strip().strip('"').strip("[]()").strip() for u in self._split(row)]
            first = lines.line()
        self.decimal_comma = self.delimiter != "," and first is not None and "," in first[1]
        self.used = _used_columns(f"{path}: row {self.header_line}", self.header, layout)
        if first is None:
            raise MeasurementError(f"{path}: header only, no samples")
        self._check_named(path, *first)
        self._first = first
        self.line_numbers = np.zeros(0, dtype=np.int64)

    def rows(self, lines: _Lines):
        """The sample rows in chunks: (their line numbers, their text, decimal commas made points)."""
        number, first = self._first
        yield np.array([number]), [self._decimal(first)]
        while batch := lines.batch():
            start = lines.number + 1
            lines.number += len(batch)
            body = [ln for ln in batch if ln.strip() and not ln.lstrip().startswith(COMMENTS)]
            numbers = (np.arange(start, start + len(batch)) if len(body) == len(batch) else
                       np.array([start + k for k, ln in enumerate(batch)
                                 if ln.strip() and not ln.lstrip().startswith(COMMENTS)]))
            yield numbers, [self._decimal(ln) for ln in body] if self.decimal_comma else body

    def _check_named(self, path, number: int, row: str) -> None:
        """Refuse a first sample row with more values than the header has names (empty
        fields after the last, a trailing delimiter, are none): a column without a name,
        or a name missing from the header that would shift the columns after it."""
        fields = self._split(row)
        values = 1 + max((i for i, f in enumerate(fields) if f.strip()), default=-1)
        if values > len(self.header):
            raise MeasurementError(f"{path}: row {number}: {values} values, the header (row "
                                   f"{self.header_line}) names {len(self.header)} columns; name every column in the "
                                   f"header (a name missing from it would shift the columns after it)")

    def _split(self, line: str) -> list[str]:
        return line.split() if self.delimiter is None else line.split(self.delimiter)

    def _decimal(self, line: str) -> str:
        return line.replace(",", ".") if self.decimal_comma else line

    def unit(self, ours: str) -> str | None:
        """What the units row says for one of our columns (lower case), or None."""
        if self.units_row is None or self.used[ours] >= len(self.units_row):
            return None
        return self.units_row[self.used[ours]].lower() or None


def _used_columns(where: str, header: list[str], layout: Layout) -> dict[str, int]:
    """The format's columns a file's ``header`` has, by their index (the coil currents too when
    it has all of them, and each injection column it has); a required one missing, or a name twice, is refused ``where``."""
    lay = layout
    need = [c for c in REQUIRED if not (c == "t" and lay.fs) and not (c == "speed_rpm" and "keyphasor" in
                                                                       [o for o in COLUMNS if lay.file_name(o) in header])]
    hints = {"t": " (or give --fs for a file without a time column)",
             "speed_rpm": " (or a keyphasor column: the speed then follows from its pulses)"}
    for c in need:
        if lay.file_name(c) not in header:
            given = f"column {lay.file_name(c)!r}, given for {c} by --columns" if c in lay.columns \
                else f"required column {c!r}"
            raise MeasurementError(f"{where}: missing {given}{hints.get(c, '')} (header: {','.join(header)})")
    for c in lay.columns:
        if lay.file_name(c) not in header:
            raise MeasurementError(f"{where}: missing column {lay.file_name(c)!r}, given for {c} by --columns "
                                   f"(header: {','.join(header)})")
    used = {c: header.index(lay.file_name(c)) for c in COLUMNS if lay.file_name(c) in header}
    for c in used:
        if header.count(lay.file_name(c)) > 1:
            raise MeasurementError(f"{where}: duplicate column {lay.file_name(c)!r}")
    extras = {c: header.index(lay.file_name(c)) for c in EXTRA_COLUMNS if header.count(lay.file_name(c)) == 1}
    extras = {c: i for c, i in extras.items() if i not in used.values()}
    if not all(c in extras for c in CURRENTS):    # the currents all four, or none
        extras = {c: i for c, i in extras.items() if c not in CURRENTS}
    used.update(extras)
    return used



def _delimiter(header: str) -> str | None:
    """Tab, semicolon or comma: the one that splits the header most; None (whitespace) when
    none does and spaces do."""
    counts = {d: header.count(d) for d in ("\t", ";", ",")}
    best = max(counts, key=counts.get)
    if counts[best]:
        return best
    return None if len(header.split()) > 1 else ","


def _is_number(text: str) -> bool:
    try:
        float(text.strip().strip('"'))
        return True
    except ValueError:
        return False


def _parse(path, table: _Table, lines: _Lines) -> dict[str, np.ndarray]:
    """Numbers of the used columns, each a float array, read a chunk of rows at a time; on
    any bad field, name its row and column."""
    names, use = list(table.used), list(table.used.values())
    parts, numbers = {name: [] for name in names}, []
    for rows, body in table.rows(lines):
        arr = _parse_rows(path, table, rows, body, names, use)
        for j, name in enumerate(names):
            parts[name].append(arr[:, j].copy())
        numbers.append(rows)
    table.line_numbers = np.concatenate(numbers)
    return {name: np.concatenate(parts.pop(name)) for name in names}


def _parse_rows(path, table: _Table, rows, body, names, use) -> np.ndarray:
    """(len(body), len(use)) numbers of some sample rows (``rows``: their line numbers)."""
    lenient = {"t"} if table.layout.fs else set()      # with --fs a time column is checked only if it is numbers
    try:
        arr = np.loadtxt(body, delimiter=table.delimiter, usecols=use, ndmin=2, dtype=float, comments=None,
                         quotechar='"')
        if arr.shape[0] == len(body):
            return arr
    except ValueError:
        pass
    ncol = len(table.header)
    arr = np.empty((len(body), len(use)))
    for r, line in enumerate(body):
        fields = table._split(line.rstrip("\r\n"))
        if len(fields) != ncol:
            raise MeasurementError(f"{path}: row {rows[r]}: {len(fields)} fields, the header has {ncol}")
        for j, (name, i) in enumerate(zip(names, use)):
            text = fields[i].strip().strip('"')
            try:
                arr[r, j] = float(text)
            except ValueError:
                if name in lenient:
                    arr[r, j] = np.nan
                    continue
                raise MeasurementError(f"{path}: row {rows[r]}, column {table.label(name)}: {text!r} "
                                       f"is not a number") from None
    return arr


def _check_finite(path, table, channels, names, allow_gaps):
    """Refuse the first value that is not a finite number (the first row that has one, its
    first such column); with gaps allowed, a displacement's is a dropout, not refused (and
    a time column --fs makes redundant is not checked, nor are the coil currents: a record
    whose currents have gaps is compared without them)."""
    skip = {name for name in names if (allow_gaps and name in DISPLACEMENTS) or (name == "t" and table.layout.fs)
            or name in CURRENTS}
    first = []
    for c, name in enumerate(names):
        if name not in skip:
            bad = np.flatnonzero(~np.isfinite(channels[name]))
            if len(bad):
                first.append((int(bad[0]), c))
    if not first:
        return
    r, c = min(first)
    name = names[c]
    hint = "; use --allow-gaps to mask short dropouts" if name in DISPLACEMENTS else ""
    raise MeasurementError(f"{path}: row {table.row(r)}, column {table.label(name)}: {float(channels[name][r])} is "
                           f"not a finite number{hint}")


def _time(path, table, channels, meta) -> np.ndarray:
    """The sample times, s: the time column (checked), or the sample count over --fs (a
    time column beside it must agree)."""
    fs = table.layout.fs
    scale = OTHER_UNITS["t"].get(table.unit("t") or "s", 1.0) if "t" in channels else 1.0
    if not fs:
        t = channels["t"] * scale if scale != 1.0 else channels["t"]
        _check_time(path, table, t)
        meta["time_from"] = "time column"
        return t
    n = table.n_rows
    t = np.arange(n) / fs
    meta["time_from"] = f"--fs {fs:g} Hz"
    if "t" in channels:
        col = channels["t"] * scale if scale != 1.0 else channels["t"]
        if np.all(np.isfinite(col)) and n > 1:
            _check_time(path, table, col)
            step = (col[-1] - col[0]) / (n - 1)
            if abs(step * fs - 1) > 0.01:
                raise MeasurementError(f"{path}: row {table.row(1)}, column {table.label('t')}: the time column "
                                       f"steps {step:.6g} s ({1 / step:.6g} Hz), --fs says {fs:g} Hz")
        else:
            meta["time_from"] += f" (column {table.name('t')!r} is not numbers and is not read)"
    if n < 2:
        raise MeasurementError(f"{path}: only {n} sample, need a record")
    return t


def _check_time(path, table, t):
    """At least two samples, time increasing, and one sampling step (within 1%)."""
    n = len(t)
    if n < 2:
        raise MeasurementError(f"{path}: only {n} sample, need a record")
    dt = np.diff(t)
    col = table.label("t")
    if np.any(dt <= 0):
        r = int(np.nonzero(dt <= 0)[0][0])
        raise MeasurementError(f"{path}: row {table.row(r + 1)}, column {col}: time {float(t[r + 1]):g} s does not "
                               f"increase (previous {float(t[r]):g} s)")
    step = float(np.median(dt))
    uneven = np.abs(dt - step) > 0.01 * step
    if uneven.any():
        r = int(np.nonzero(uneven)[0][0])
        raise MeasurementError(f"{path}: row {table.row(r + 1)}, column {col}: sampling step {dt[r]:.6g} s differs "
                               f"by more than 1% from the record's {step:.6g} s")


def _check_displacements(path, table, channels, gap):
    """Displacements to metres (--units, else the units row, else metres), each within the
    bearing gap (a file in mm or um without its unit fails here)."""
    given = table.layout.units
    for c in DISPLACEMENTS:
        said = UNIT_NAMES.get(table.unit(c) or "")
        if given and said and said != given:
            raise MeasurementError(f"{path}: {table.units_place}, column {table.label(c)}: the units row says "
                                   f"{said}, --units says {given}")
        unit = given or said or "m"
        if UNITS[unit] != 1.0:
            channels[c] = channels[c] * UNITS[unit]
        v = channels[c]
        big = np.abs(v) > gap
        if big.any():
            r = int(np.nonzero(big)[0][0])
            read_as = f"{float(v[r]) / UNITS[unit]:g} {unit}" if unit != "m" else f"{float(v[r]):g}"
            why = (f"; displacements must be in metres, or give their unit: --units {'|'.join(UNITS)}"
                   if unit == "m" else f"; are they in {unit}?")
            raise MeasurementError(f"{path}: row {table.row(r)}, column {table.label(c)}: {read_as} is larger than "
                                   f"the bearing gap {gap:g} m{why}")


def _check_speed(path, table, speed, at_rest: bool = False):
    """The speed is above zero; ``at_rest``: zero or above (an injection record of the rotor
    levitated at rest)."""
    scale = OTHER_UNITS["speed_rpm"].get(table.unit("speed_rpm") or "rpm", 1.0)
    speed *= scale
    bad = speed < 0 if at_rest else speed <= 0
    if np.any(bad):
        r = int(np.nonzero(bad)[0][0])
        raise MeasurementError(f"{path}: row {table.row(r)}, column {table.label('speed_rpm')}: speed "
                               f"{float(speed[r]):g} rpm must be {'zero or ' if at_rest else ''}above zero")


def _keyphasor(path, table, channels, meta) -> np.ndarray:
    """The keyphasor as pulses (1 on the first sample at or after the mark passes): a 0/1
    column of single-sample pulses as it is; anything else (an analogue voltage, or wider
    pulses) by its threshold crossings, at --keyphasor-level or mid-level, with hysteresis,
    on the pulses' leading edge (rising when the signal spends less than half of each
    revolution beyond the threshold, else falling)."""
    v = channels["keyphasor"]
    level = table.layout.keyphasor_level
    col = table.label("keyphasor")
    ones = v == 1
    if level is None and np.all((v == 0) | ones) and not np.any(ones[1:] & ones[:-1]):
        meta["keyphasor_from"] = "pulses (0/1)"
        return v
    lo, hi = float(np.min(v)), float(np.max(v))
    rows = f"rows {table.row(0)}-{table.row(len(v) - 1)}"
    if hi - lo <= 0:
        raise MeasurementError(f"{path}: {rows}, column {col}: the keyphasor stays at {lo:g} V: no once-per-revolution "
                               f"pulse")
    if level is not None and not lo < level < hi:
        raise MeasurementError(f"{path}: {rows}, column {col}: --keyphasor-level {level:g} V is outside the "
                               f"keyphasor's range [{lo:g}, {hi:g}] V")
    thr = 0.5 * (lo + hi) if level is None else level
    h = min(KEYPHASOR_HYSTERESIS * (hi - lo), 0.5 * (thr - lo), 0.5 * (hi - thr))
    rising = np.mean(v > thr) < 0.5
    s = v if rising else -v
    th = thr if rising else -thr
    state = np.where(s >= th, 1, np.where(s < th - h, -1, 0))
    at = np.nonzero(state)[0]
    st = state[at]
    fired = at[1:][(st[1:] == 1) & (st[:-1] == -1)]
    pulses = np.zeros(len(v))
    pulses[fired] = 1.0
    how = "mid-level" if level is None else "--keyphasor-level"
    meta["keyphasor_from"] = (f"{'rising' if rising else 'falling'} crossings of {thr:g} V ({how}; the signal spans "
                              f"{lo:g} to {hi:g} V): {len(fired)} pulses")
    if len(fired) < 3 and "speed_rpm" not in channels:
        raise MeasurementError(f"{path}: {rows}, column {col}: {len(fired)} keyphasor pulses (crossings of {thr:g} V); "
                               f"without a speed column the record needs at least 3")
    return pulses


def _slip(path, channels, machine):
    """(slip_hz, where it came from): the column, else the machine's slip table at the speed."""
    if "slip_hz" in channels:
        return channels["slip_hz"], "slip_hz column"
    if machine is None:
        raise MeasurementError(f"{path}: no 'slip_hz' column and no machine slip table to take it from")
    from twin.core.slip import slip_hz as table_slip
    return table_slip(machine, channels["speed_rpm"]), "slip table"


def _remove_offsets(channels, allow_gaps):
    """Subtract each displacement channel's mean (the probe offset) in place, and, with gaps
    allowed, set the masked samples to 0; return the offsets, m."""
    offsets = {}
    for c in DISPLACEMENTS:
        v = channels[c]
        offsets[c] = float(np.nanmean(v))
        v -= offsets[c]              # in place: the arrays are the reader's own
        if allow_gaps:
            channels[c] = np.where(np.isfinite(channels[c]), channels[c], 0.0)
    return offsets


#: a straight line (or a ramp's polynomial) through the keyphasor crossings is kept unless
#: its crossing-time residuals exceed the sampling quantisation (h^2/12 each): their sum of
#: squares over h^2/12 must pass both this ratio to the degrees of freedom and this many
#: standard deviations of a sum of uniform errors (sqrt(0.8 dof)). Quantisation alone
#: leaves at most 1.28-1.33 from 50 crossings up (the slow sawtooth of a period just off
#: a whole number of samples; measured over periods and phases), up to 1.7 for a handful,
#: which the second bound covers; 0 of 792 steady records of random speeds, rates and
#: lengths went past 1.39.
QUANTISATION_RATIO = 1.5
QUANTISATION_Z = 5.0


def rotor_angle(t, speed_rpm, keyphasor=None, details: dict | None = None):
    """Rotor angle theta(t), rad, and how it was found.

    With a keyphasor: the crossing times t_k = t[pulse k] - dt/2 are regressed on the
    revolution number k (a line at steady speed, a polynomial for a ramp), so no single
    sample's timing decides the phase. When that regression leaves crossing-time residuals
    beyond the sampling quantisation (a wandering speed; see ``beyond_quantisation``), theta
    instead passes through every crossing as a smoothing spline of the revolution count
    whose residual at the crossings is the quantisation's own (h^2/12 per crossing time),
    so it follows the wander and not the quantisation (``smooth_count``). Revolutions are
    numbered pulse to pulse by the speed column, or, without one (``speed_rpm`` None), by
    the local median of the pulse intervals; the line is then kept unless it leaves more
    than the quantisation. Without a keyphasor, the speed column is integrated and
    theta(0) = 0, so 1X phases are not referenced to the mark. ``details``, if given,
    receives how the angle was fitted (``angle_fit``) and the crossings' residual ratio."""
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    details = {} if details is None else details
    if keyphasor is not None:
        idx = np.nonzero(np.asarray(keyphasor) > 0.5)[0]
        if len(idx) >= 3:
            tk = t[idx] - 0.5 * dt
            if speed_rpm is not None:
                # number the revolutions pulse to pulse: the speed column's angle over each
                # interval, rounded, so a doubled (0) or missed (2) pulse cannot shift the count
                w = np.asarray(speed_rpm, float) * math.pi / 30
                th_sp = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
                inc = np.round(np.diff(np.interp(tk, t, th_sp)) / (2 * math.pi))
                steady = np.ptp(w) < 1e-3 * np.mean(w)
            else:
                inc = pulse_increments(tk)
                steady = None          # the crossings decide
            k = np.concatenate([[0.0], np.cumsum(inc)])
            keep = np.concatenate([[True], inc > 0])
            tk, k = tk[keep], k[keep]
            sc = (t[-1] - t[0]) or 1.0
            ramp_deg = min(5, max(2, len(tk) // 10))     # a ramp: at least constant acceleration
            if steady is None:
                line = np.polynomial.polynomial.polyfit((tk - t[0]) / sc, k, 1)
                steady = not beyond_quantisation(*crossing_residuals(tk, k, t[0], sc, line, dt))
            deg = 1 if steady else ramp_deg
            # revolution count as a polynomial of time, then theta = 2 pi count
            coef = np.polynomial.polynomial.polyfit((tk - t[0]) / sc, k, deg)
            count = np.polynomial.polynomial.polyval((t - t[0]) / sc, coef)
            ratio, dof = crossing_residuals(tk, k, t[0], sc, coef, dt)
            r_time = crossing_time_residuals(tk, k, t[0], sc, coef)
            details.update(angle_fit="line" if deg == 1 else f"polynomial of degree {deg}", angle_terms=deg + 1,
                           crossing_residual_ratio=ratio,
                           crossing_jitter=timing_variance(r_time, dt) / (dt * dt / 12))
            if beyond_quantisation(ratio, dof) and wanders(r_time):
                smooth = smooth_count(tk, k, t[0], sc, coef, dt, t)
                if smooth is not None:
                    count = smooth
                    details["angle_fit"] = "smoothing spline through the crossings (the speed wanders)"
            return 2 * math.pi * count, "keyphasor"
    details.update(angle_fit="speed column")
    w = np.asarray(speed_rpm, float) * math.pi / 30
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    return theta, "speed column (no keyphasor: phases not referenced)"


def pulse_increments(tk) -> np.ndarray:
    """Revolutions between successive crossings, from their intervals against the running
    median of five: 1 each, 0 for a doubled pulse, 2 for a missed one."""
    from scipy.ndimage import median_filter

    period = np.diff(tk)
    local = median_filter(period, size=5, mode="nearest")
    return np.maximum(np.round(period / local), 0.0)


def _count_rate(tk, t0, sc, coef):
    """d count / dt of the polynomial count at tk, revolutions per second."""
    return np.polynomial.polynomial.polyval((tk - t0) / sc, np.polynomial.polynomial.polyder(coef)) / sc


def crossing_residuals(tk, k, t0, sc, coef, h) -> tuple[float, int]:
    """(sum of the squared crossing-time residuals of the polynomial count, over h^2/12 and
    per degree of freedom; the degrees of freedom). A count residual r is a time residual
    r / (d count / dt)."""
    dof = len(tk) - len(coef)
    if dof < 1:
        return 0.0, 0
    r_time = crossing_time_residuals(tk, k, t0, sc, coef)
    return float(np.sum(r_time ** 2) / (h * h / 12) / dof), dof


def crossing_time_residuals(tk, k, t0, sc, coef) -> np.ndarray:
    """The crossings' time residuals from the polynomial count, s."""
    return (k - np.polynomial.polynomial.polyval((tk - t0) / sc, coef)) / _count_rate(tk, t0, sc, coef)


#: the pulses' jitter is read within blocks of this many successive crossings
JITTER_BLOCK = 4
#: the most the sampling's quantisation shows within such blocks, in units of h^2/12 (a
#: pulse phase stepping phi of a sample a revolution: at most 1.33, at phi = 0.31)
JITTER_SHOWN = 1.5


#: a wander is told from the pulses' jitter at this false-alarm probability (``wanders``)
WANDER_P = 1e-4


def wanders(r_time: np.ndarray) -> bool:
    """Whether the crossings' time residuals wander: blocks of JITTER_BLOCK successive
    crossings differ in their means by more than their scatter within allows (an F test
    at WANDER_P). Jitter independent from pulse to pulse, of any size, scatters the block
    means only by its own scatter over the block; a wander slow against the revolutions
    moves them together. Too few blocks to tell: the variance test alone decides."""
    nb = len(r_time) // JITTER_BLOCK
    if nb < 3:
        return True
    blocks, within = _scatter_within_blocks(r_time)
    between = JITTER_BLOCK * float(np.var(blocks.mean(axis=1), ddof=1))
    return between > f_isf(WANDER_P, nb - 1, nb * (JITTER_BLOCK - 1)) * max(within, 1e-300)


def _scatter_within_blocks(r_time: np.ndarray) -> tuple[np.ndarray, float]:
    """(the residuals in blocks of JITTER_BLOCK successive crossings, their variance about
    each block's own mean)."""
    nb = len(r_time) // JITTER_BLOCK
    blocks = r_time[:nb * JITTER_BLOCK].reshape(nb, JITTER_BLOCK)
    return blocks, float(np.sum((blocks - blocks.mean(axis=1, keepdims=True)) ** 2) / (nb * (JITTER_BLOCK - 1)))


def timing_variance(r_time: np.ndarray, h: float) -> float:
    """The variance of each crossing's own timing error, s^2: the sampling's quantisation,
    h^2/12 (a crossing uniform within a sample), or the jitter of the pulses from one to
    the next where that is more than the quantisation can show (JITTER_SHOWN). The jitter
    is the crossings' scatter about their own mean within blocks of JITTER_BLOCK, which a
    wander slow against the revolutions hardly moves. A revolution of a whole number of
    samples whose crossings fall on the samples themselves puts each pulse on that sample
    or the next (by rounding, or by the trigger's noise): a one-sample jitter of variance
    up to h^2/4, independent from pulse to pulse, which is timing, not a wandering speed."""
    quantisation = h * h / 12
    if len(r_time) < 2 * JITTER_BLOCK:
        return quantisation
    within = _scatter_within_blocks(r_time)[1]
    return within if within > JITTER_SHOWN * quantisation else quantisation


def beyond_quantisation(ratio: float, dof: int) -> bool:
    """Whether crossing-time residuals of ``ratio`` (per degree of freedom, in units of the
    quantisation variance h^2/12) over ``dof`` degrees of freedom are more than the
    sampling quantisation leaves: above QUANTISATION_RATIO (what its deterministic
    patterns reach) and QUANTISATION_Z standard deviations above 1 (a sum of uniform
    errors has variance 0.8 per term in these units)."""
    if dof < 3:
        return False
    return ratio > QUANTISATION_RATIO and ratio > 1.0 + QUANTISATION_Z * math.sqrt(0.8 / dof)


def smooth_count(tk, k, t0, sc, coef, h, t):
    """The revolution count at times ``t`` through the crossings (tk, k): the polynomial
    count plus a cubic smoothing spline of what it leaves at the crossings, its smoothing
    chosen so that the weighted residual at the crossings is their timing's (each
    crossing time uniform within a sample: variance h^2/12, a count variance of
    (rate h)^2/12; the pulses' jitter where that is more, timing_variance), not less: the
    timing is noise, not signal. Linear beyond the
    first and last crossings; monotone (a non-increasing count falls back to a monotone
    cubic through the smoothed crossings). None when the spline cannot be made."""
    from scipy.interpolate import PchipInterpolator, make_smoothing_spline
    from scipy.optimize import brentq

    n = len(tk)
    if n < 5:
        return None
    rate = _count_rate(tk, t0, sc, coef)
    y = k - np.polynomial.polynomial.polyval((tk - t0) / sc, coef)
    wt = 1.0 / (rate ** 2 * timing_variance(y / rate, h))     # 1 / count variance of each crossing
    u = (tk - t0) / sc

    def chi(log_lam):
        spl = make_smoothing_spline(u, y, w=wt, lam=math.exp(log_lam))
        return float(np.sum(wt * (y - spl(u)) ** 2)) - n

    lo, hi = -40.0, 40.0
    try:
        if chi(hi) <= 0:          # even the smoothest fit is within the quantisation
            return None
        if chi(lo) >= 0:
            return None
        log_lam = brentq(chi, lo, hi, xtol=1e-3)
        spl = make_smoothing_spline(u, y, w=wt, lam=math.exp(log_lam))
    except (ValueError, np.linalg.LinAlgError):
        return None
    ut = (t - t0) / sc
    g = spl(np.clip(ut, u[0], u[-1]))
    d = spl.derivative()
    g = np.where(ut < u[0], g + d(u[0]) * (ut - u[0]), g)
    g = np.where(ut > u[-1], g + d(u[-1]) * (ut - u[-1]), g)
    count = np.polynomial.polynomial.polyval(ut, coef) + g
    if np.all(np.diff(count) > 0):
        return count
    smoothed = np.polynomial.polynomial.polyval(u, coef) + spl(u)
    if not np.all(np.diff(smoothed) > 0):
        return None
    mono = PchipInterpolator(tk, smoothed, extrapolate=True)
    return mono(t)


# writing ----------------------------------------------------------------------------


#: the gzip level of a .csv.gz: its speed is the writer's (level 6 took twice as long as the
#: numbers' formatting for a file a fifth smaller)
GZIP_LEVEL = 2
#: each column of the format as printf writes it: (decimals, fixed or scientific)
_TEXT = {"t": (6, "f"), **dict.fromkeys(DISPLACEMENTS, (6, "e")), "speed_rpm": (3, "f"), "slip_hz": (4, "f"),
         "keyphasor": (0, "d"), **dict.fromkeys(EXTRA_COLUMNS, (6, "e"))}


def csv_chunks(res: Result, rows: int = 20000, t0: float | None = None, header: bool = True):
    """The measurement-format CSV of a result (t from ``t0``, default its first sample), in
    chunks of ``rows`` lines, after its header row (``header``); the EXTRA_COLUMNS the
    result has follow the format's own. A file written block by block gives each block
    the record's t0 and the first the header. The numbers are printf's (%.6f for t, %.6e
    for displacements and currents, %.3f rpm, %.4f Hz, %d), formatted a column at a time."""
    names = [*COLUMNS, *(c for c in EXTRA_COLUMNS if c in res)]
    if header:
        yield ",".join(names).encode() + b"\n"
    if t0 is None:
        t0 = res.t[0] if len(res.t) else 0.0
    for i in range(0, len(res.t), rows):
        sl = slice(i, i + rows)
        yield number_text.rows([_column_text(c, res.t[sl] - t0 if c == "t" else res[c][sl]) for c in names])


def _column_text(name: str, values) -> np.ndarray:
    decimals, kind = _TEXT[name]
    if kind == "d":
        return number_text.integer(values)
    return (number_text.fixed if kind == "f" else number_text.scientific)(values, decimals)


def to_csv_bytes(res: Result) -> bytes:
    """The measurement-format CSV of a result (t from 0)."""
    return b"".join(csv_chunks(res))


def record_names(res: Result) -> list[str]:
    """The columns a result's file has: the format's, then the EXTRA_COLUMNS it has."""
    return [*COLUMNS, *(c for c in EXTRA_COLUMNS if c in res)]


class RecordWriter:
    """A measurement file's body written to the binary file ``out``, block by block, as its
    name ``path`` says: Parquet (.parquet), gzip CSV (.gz) or CSV. ``write(res, t0)`` adds a
    block (t from ``t0``), ``close(sidecar)`` ends the file (a Parquet file's metadata takes
    the sidecar's facts)."""

    def __init__(self, out, path):
        self.out, self.is_parquet = out, parquet.SUFFIX == Path(path).suffix
        self._gz = gzip.GzipFile(filename="", mode="wb", fileobj=out, compresslevel=GZIP_LEVEL, mtime=0) \
            if Path(path).suffix == ".gz" else None
        self._blocks, self._started = None, False

    def write(self, res: Result, t0: float) -> None:
        if self.is_parquet:
            self._parquet_block(res, t0)
        else:
            text = self._gz or self.out
            for chunk in csv_chunks(res, t0=t0, header=not self._started):
                text.write(chunk)
        self._started = True

    def _parquet_block(self, res: Result, t0: float) -> None:
        names = record_names(res)
        if self._blocks is None:
            self._blocks = parquet.ParquetBlocks(self.out, names)
        self._blocks.write({c: res.t - t0 if c == "t" else res[c] for c in names})

    def close(self, sidecar: dict | None = None) -> None:
        if self._blocks is not None:
            self._blocks.close(sidecar)
        if self._gz is not None:
            self._gz.close()


def write(res: Result, path, sidecar: dict | None = None) -> None:
    """Write ``res`` as a measurement file (Parquet when the name ends in .parquet, gzip when
    it ends in .gz, else CSV), atomically. ``sidecar``: a description written as JSON beside
    it (name.json), like the examples' (and, in a Parquet file, as its metadata)."""
    path = Path(path)
    with atomic_file(path) as f:
        writer = RecordWriter(f, path)
        writer.write(res, res.t[0] if len(res.t) else 0.0)
        writer.close(sidecar)
    if sidecar is not None:
        write_sidecar(path, sidecar)


def write_sidecar(path, sidecar: dict) -> None:
    """The description of the measurement file ``path``, as JSON beside it (name.json)."""
    atomic_write_bytes(sidecar_path(path), (json.dumps(sidecar, indent=1, sort_keys=True) + "\n").encode())


def read_sidecar(path, record: Result | None = None) -> dict | None:
    """The sidecar's facts of the measurement file ``path``: a Parquet file's own metadata
    (``record.meta["sidecar"]``, as read), else the JSON beside it (name.json), else None."""
    if record is not None and record.meta.get("sidecar") is not None:
        return record.meta["sidecar"]
    beside = sidecar_path(path)
    if not beside.exists():
        return None
    try:
        facts = json.loads(beside.read_text())
    except (OSError, ValueError) as e:
        raise MeasurementError(f"{beside}: the sidecar of {path} is not JSON ({e})") from None
    if not isinstance(facts, dict):
        raise MeasurementError(f"{beside}: the sidecar of {path} is not a JSON object")
    return facts


def sidecar_path(path) -> Path:
    path = Path(path)
    name = path.name
    for suf in (".csv.gz", ".csv", ".gz", ".parquet"):
        if name.endswith(suf):
            name = name[: -len(suf)]
            break
    return path.with_name(name + ".json")
