"""The ``sispo`` console entry point.

``sispo --batch ...`` and the subcommands run headless through
:mod:`pipeline.cli` without importing Qt; ``sispo`` alone or with a project
file opens the GUI.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Dispatch to the batch command line or the GUI; returns the exit code."""
    from pipeline import cli

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in cli.SUBCOMMANDS:
        return cli.main(argv)
    args = cli.build_parser().parse_args(argv)
    if args.batch:
        return cli.main(argv)
    from .main_window import run_gui

    return run_gui(args.project)


if __name__ == "__main__":
    sys.exit(main())
