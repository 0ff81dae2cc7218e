"""Every command's outputs, wired in one place: its report (twin.core.report.Report) as
text on stdout and as each file it was asked for. The formats are the modules of
twin/cli/formats, one a format (its option, the path it writes, how it writes it), so a
new format is one new module there and every command that reports has it."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from twin.cli.formats import FORMATS
from twin.core.errors import UsageError
from twin.core.report import Report
from twin.io.output import refuse_overwrite


@dataclass(frozen=True)
class Output:
    """What a command gives out: its ``report``; ``record(path)`` drawing its Rerun
    recording (twin.io.recording, from the report and what the command read), when it has
    one; ``text``, when the command's terminal text adds to ``report.format()``."""
    report: Report
    record: Callable[[str], None] | None = None
    text: str | None = None


def add_options(parser, what: str | None, recording: str | None = None) -> None:
    """Each format's option: ``what`` the report is ("the diagnosis": --json), ``recording``
    what its recording shows (--rrd); None where the command has no such output."""
    for fmt in FORMATS:
        fmt.add_option(parser, what, recording)


def output_paths(args) -> list[str]:
    """The files the formats were asked to write."""
    return [p for p in (fmt.path(args) for fmt in FORMATS) if p]


def refuse_overwrites(args, *inputs, more=(), records=()) -> None:
    """Refuse (UsageError) any output (the formats', and ``more``) that is one of the inputs,
    or the sidecar of one of the measurement files ``records`` (those among the inputs too)."""
    sidecars = {}
    if records:
        from twin.analysis.measurement import sidecar_path
        sidecars = {Path(sidecar_path(r)).resolve(): r for r in records if r}
    for out in [*output_paths(args), *more]:
        refuse_overwrite(out, *inputs, *records)
        if out is not None and Path(out).resolve() in sidecars:
            raise UsageError(f"{out} is the sidecar of the input {sidecars[Path(out).resolve()]} (how it was made); "
                             "refusing to overwrite it")


def emit(args, output: Output, only: tuple[str, ...] | None = None) -> None:
    """The output in every format asked for (``only``: just those named), text first."""
    for fmt in FORMATS:
        if only is None or fmt.NAME in only:
            fmt.write(args, output)


def recording():
    """twin.io.recording, imported when a recording is made (it imports Rerun)."""
    from twin.io import recording as module
    return module
