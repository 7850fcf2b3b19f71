"""`sonarhil golden`: check the committed golden traces against fresh recordings, or re-record them.

sonarhil golden --list
sonarhil golden [--check] [NAME...]     exit 1 with the first differing event on a mismatch
sonarhil golden --update [NAME...]      re-record on purpose (then review `git diff traces/`)
"""

from __future__ import annotations

import argparse
from pathlib import Path

from conformance import (
    golden,
    golden_sessions,  # noqa: F401  (registers the sessions)
)
from sonarhil.options import HelpFormatter

DESCRIPTION = """\
Check the golden traces: re-record each golden session (a fixed driver program against the
emulators, in virtual time, with a fixed seed) and compare it with its committed trace in
traces/, event by event. With --update, re-record and overwrite the traces on purpose (after
changing an emulator's behaviour); review the change with git diff traces/.

The traces live in a source checkout's traces/: an installed copy (pip install) has none, so
there golden refuses with exit 2 unless --dir DIR names a directory of traces.

Exit status: 0 all equal, 1 a difference (the first differing event is shown) or a missing
trace, 2 outside a checkout without --dir."""

EPILOG = """\
examples:
  sonarhil golden                                check every golden trace
  sonarhil golden --list                         the golden sessions, one a line
  sonarhil golden --update srf02-serial          re-record one (then review git diff traces/)"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "golden",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    golden.add_arguments(p)
    p.set_defaults(func=run)


def in_checkout() -> bool:
    """Whether the default traces/ is a source checkout's (an installed wheel has none)."""
    return golden.DEFAULT_DIR.is_dir() and (golden.DEFAULT_DIR.parent / "pyproject.toml").is_file()


def run(args: argparse.Namespace) -> int:
    if not args.list and args.dir is None and not in_checkout():
        raise ValueError(
            "the golden traces belong to a source checkout (traces/ beside pyproject.toml), and this sonarhil "
            f"is an installed copy ({golden.DEFAULT_DIR.parent}); run it in a checkout, or give --dir DIR"
        )
    if args.dir is not None and not args.update and not args.list and not Path(args.dir).is_dir():
        raise ValueError(f"--dir {args.dir}: no such directory (of golden traces to check)")
    return golden.run(args)
