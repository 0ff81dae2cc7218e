"""The ``twin`` command line: one module per command, registered in COMMANDS.

Units at the edges: rpm, Hz, s, um where the option says so. Bad input (any TwinError)
is one line on stderr and exit status 2; a run that had to stop exits with status 3.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from twin.cli import (batch, bode, campbell, compare, demo, diagnose, identify, modes, ringing, simulate, spin, stability,
                      view)
from twin.core import plugins
from twin.core.errors import TwinError, UnstableMachine
from twin.core.progress import notices_to

COMMANDS = (simulate, modes, stability, identify, campbell, compare, diagnose, ringing, spin, bode, view, demo, batch)


def version() -> str:
    """The installed package's version (its metadata), where this twin lives, and the Python."""
    import importlib.metadata

    import twin
    try:
        number = importlib.metadata.version("twin")
    except importlib.metadata.PackageNotFoundError:     # run from a checkout that was never installed
        number = twin.__version__
    return f"twin {number} from {Path(twin.__file__).parent} (Python {sys.version.split()[0]})"


class _Version(argparse.Action):
    """--version: the version looked up (package metadata) only when it is asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="twin", description="Digital twin of an AMB spindle with an induction motor.")
    parser.add_argument("--version", action=_Version, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:          # the commands, each with its line, rather than "required: command"
        print(parser.format_help().rstrip() + "\n\n'twin COMMAND --help' shows a command's options.", file=sys.stderr)
        return 2
    notices_to(lambda message: print(f"twin {args.command}: {message}", file=sys.stderr, flush=True))
    try:
        plugins.load_all(getattr(args, "plugin", None))   # the user's effects, before any machine is read
        return args.func(args)
    except UnstableMachine as e:   # nothing computed of it would describe the machine
        print(f"twin {args.command}: {e}", file=sys.stderr)
        return 3
    except TwinError as e:
        print(f"twin {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"twin {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:   # output piped into head, say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        notices_to(None)


if __name__ == "__main__":
    sys.exit(main())
