"""twin view: open a saved recording in the Rerun viewer."""
from __future__ import annotations

from pathlib import Path

from twin.core.errors import UsageError

NAME = "view"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="open a saved recording in the Rerun viewer (analytics and update "
                                  "checks off: see 'twin view --help')",
                       description=run.__doc__)
    s.add_argument("path", metavar="PATH", help="a .rrd recording")
    s.set_defaults(func=run)


def run(args) -> int:
    """Open a saved recording in the Rerun viewer.

    Privacy: the Rerun viewer sends anonymous usage analytics and checks for updates by
    default. Turn analytics off once with `rerun analytics disable` (`rerun analytics
    config` shows the setting). Turn the update check off in the viewer's settings
    (menu > Settings: "Check for updates on startup"); Rerun 0.41 keeps it as a saved
    preference and has no command-line or environment switch for it. Recordings that
    twin writes never touch the network."""
    from twin.io import recording

    if not Path(args.path).exists():
        raise UsageError(f"{args.path}: no such recording")
    try:
        return recording.view(args.path)
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
