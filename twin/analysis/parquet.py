"""Measurement files in Apache Parquet (docs/measurement-format.md): the format's columns,
typed (float64, the keyphasor int8), each with its unit as field metadata (``unit``), the
sidecar's facts as the file's key-value metadata (``twin.sidecar``, JSON); the floats in the
BYTE_STREAM_SPLIT encoding (a third smaller, and faster to read, than plain) and zstd.
pyarrow is imported here only, when a Parquet file is read or written.

``ParquetBlocks`` writes a record block by block (row groups of ROW_GROUP rows);
``read_columns`` reads the columns a reader asks for, as float64 arrays, with the file's
column names, units and metadata. A file pyarrow cannot read is a MeasurementError.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from twin.core.errors import MeasurementError
from twin.core.result import UNITS

MAGIC = b"PAR1"
SUFFIX = ".parquet"
SIDECAR_KEY = "twin.sidecar"      # the file's key-value metadata: the sidecar, as JSON
UNIT_KEY = "unit"                 # a field's metadata: its unit
ROW_GROUP = 1 << 17               # rows a row group (about 26 s at 5 kHz)
COMPRESSION, COMPRESSION_LEVEL = "zstd", 1   # level 1: a file as small as at 3, read as fast, written sooner
TYPES = {"keyphasor": "int8"}     # every other column float64
UNIT_OF = {**UNITS, "t": "s"}


def is_parquet(path) -> bool:
    """Whether ``path`` names a Parquet file (its suffix, or its first bytes)."""
    path = Path(path)
    if path.suffix == SUFFIX:
        return True
    try:
        with open(path, "rb") as f:
            return f.read(4) == MAGIC
    except OSError:
        return False


def _schema(names: list[str]):
    import pyarrow as pa

    return pa.schema([pa.field(n, getattr(pa, TYPES.get(n, "float64"))(),
                               metadata={UNIT_KEY: UNIT_OF.get(n, "")}) for n in names])


class ParquetBlocks:
    """A Parquet measurement file written block by block to the binary file ``out``: the
    columns ``names``; ``write(columns)`` takes a dict of arrays (a block's), ``close(facts)``
    puts the sidecar's facts in the file's metadata and ends it. The same blocks give the
    same bytes."""

    def __init__(self, out, names: list[str]):
        import pyarrow.parquet as pq

        self.names, self._held, self._rows = list(names), [], 0
        floats = [n for n in self.names if n not in TYPES]
        self._writer = pq.ParquetWriter(out, _schema(self.names), compression=COMPRESSION,
                                        compression_level=COMPRESSION_LEVEL, use_dictionary=list(TYPES),
                                        use_byte_stream_split=floats)

    def write(self, columns: dict[str, np.ndarray]) -> None:
        self._held.append({n: np.asarray(columns[n], dtype=TYPES.get(n, "float64")) for n in self.names})
        self._rows += len(columns[self.names[0]])
        if self._rows >= ROW_GROUP:
            self._flush()

    def _flush(self) -> None:
        import pyarrow as pa

        if self._held:
            table = pa.table({n: np.concatenate([b[n] for b in self._held]) for n in self.names},
                             schema=self._writer.schema)
            self._writer.write_table(table, row_group_size=max(len(table), 1))
        self._held, self._rows = [], 0

    def close(self, facts: dict | None = None) -> None:
        self._flush()
        if facts is not None:
            self._writer.add_key_value_metadata({SIDECAR_KEY: json.dumps(facts, sort_keys=True)})
        self._writer.close()


class Columns:
    """What ``read_columns`` found: the file's column names (``header``), each one's unit
    from its field metadata (``units``, lower case; None where it has none), the row count,
    and the sidecar's facts of its metadata (``facts``, or None)."""

    def __init__(self, header: list[str], units: dict[str, str | None], rows: int, facts: dict | None):
        self.header, self.units, self.rows, self.facts = header, units, rows, facts


def open_file(path: Path):
    """(pyarrow's ParquetFile, its Columns); a file that is not Parquet is a MeasurementError."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        f = pq.ParquetFile(path)
    except OSError as e:
        if not path.exists() or path.is_dir():
            raise MeasurementError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
        raise MeasurementError(f"{path}: not a Parquet file ({e})") from None
    except pa.ArrowException as e:
        raise MeasurementError(f"{path}: not a Parquet file ({e})") from None
    schema = f.schema_arrow
    units = {}
    for field in schema:
        unit = (field.metadata or {}).get(UNIT_KEY.encode())
        units[field.name] = unit.decode().strip().lower() or None if unit else None
    meta = f.metadata.metadata or {}      # the file's key-value metadata (written at its end)
    facts = None
    if SIDECAR_KEY.encode() in meta:
        try:
            facts = json.loads(meta[SIDECAR_KEY.encode()])
        except ValueError:
            facts = None
    return f, Columns(list(schema.names), units, f.metadata.num_rows, facts)


def read_columns(path: Path, f, names: list[str], label, lenient=frozenset()) -> dict[str, np.ndarray]:
    """The columns ``names`` of the open file ``f`` as writable float64 arrays (a missing value
    NaN); a column that is not numbers is a MeasurementError naming it (``label(name)``), or
    NaN when it is ``lenient``."""
    import pyarrow as pa

    out = {}
    for name in names:          # a column at a time: the file's memory is one column's at most
        try:
            column = f.read(columns=[name]).column(0)
        except (OSError, pa.ArrowException) as e:
            raise MeasurementError(f"{path}: cannot read column {label(name)} ({e})") from None
        if not (pa.types.is_floating(column.type) or pa.types.is_integer(column.type)
                or pa.types.is_boolean(column.type)):
            if name not in lenient:
                raise MeasurementError(f"{path}: column {label(name)}: {column.type} values are not numbers")
            out[name] = np.full(len(column), np.nan)
            continue
        values = column.to_numpy(zero_copy_only=False)
        writable = values.dtype == np.float64 and values.flags.writeable and values.base is None
        out[name] = values if writable else np.array(values, dtype=float)    # the checks scale in place
        del column, values
    return out
