"""The ``femmelan`` command: parse, call the library, print, set the exit status.

Exit status: 0 success, 1 a run that failed (Newton), 2 bad input (nothing computed),
130 interrupted (:mod:`femmelan.cli.common`).  The command groups are the modules of
:data:`GROUPS`, each with ``add_parsers(subparsers)`` that gives every command its
``handler`` (``handler(args) -> exit status``); a new group is a new module plus one
entry there.  This package is the only one that prints or configures logging.
"""

from __future__ import annotations

import argparse
import logging
import sys

from .._version import __version__
from . import export, run, stability, static, studies, thresholds
from .common import EXIT_INTERRUPTED, EXIT_USAGE, Parser, UsageError, one_line

__all__ = ["build_parser", "main", "GROUPS"]

#: the command groups, in the order of ``femmelan --help``
GROUPS = (run, static, studies, thresholds, stability, export)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="femmelan", description="Finite elements for the nonlinear dynamics "
                                    "of a two-cable Melan suspension bridge (torsional instability).")
    parser.add_argument("--version", action="version", version=f"femmelan {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=max(logging.WARNING - 10 * args.verbose, logging.DEBUG),
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return args.handler(args)
    except UsageError as err:
        print(f"femmelan {args.command}: error: {one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("femmelan: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
