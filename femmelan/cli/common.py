"""What the command groups of ``femmelan`` share: exit codes, the usage error, the
parser class, shared options (the case and its ``--set`` overrides, ``--json``, where
study runs go) and their checks, JSON printing."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED", "UsageError", "Parser", "command",
           "case_arguments", "json_argument", "executor_arguments", "check_execution", "run_cache", "executor", "load",
           "print_json", "figure_path", "save_figure", "result_file"]

#: exit statuses: success, a run that failed (Newton), bad input (nothing computed), interrupted
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """Bad input from the user: one line on stderr, exit status 2."""


#: the characters at which ``str.splitlines`` breaks a line, as the escapes a message shows
_LINE_BREAKS = str.maketrans({c: c.encode("unicode_escape").decode("ascii") for c in
                              "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"})


def one_line(text: str) -> str:
    """``text`` on one line: its line-breaking characters (a key given on the command line may
    hold any, e.g. ``\x1e``) written as escapes."""
    return str(text).translate(_LINE_BREAKS)


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (no usage block), exit status 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def command(sub, name: str, handler, help: str) -> argparse.ArgumentParser:
    """The parser of command ``name`` (``handler(args) -> exit status`` runs it)."""
    p = sub.add_parser(name, help=help)
    p.set_defaults(handler=handler)
    return p


def case_arguments(p: argparse.ArgumentParser) -> None:
    """The positional case file and its repeatable ``--set SECTION.KEY=VALUE`` overrides."""
    p.add_argument("case", help="case file (TOML), e.g. cases/tacoma.toml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a case key (repeatable), e.g. --set initial.amplitude=0.75")


def json_argument(p: argparse.ArgumentParser, what: str = "") -> None:
    """``--json``: print ``what`` (e.g. "the summary") as one JSON object on stdout."""
    what = f"{what} " if what else ""
    p.add_argument("--json", action="store_true", help=f"print {what}as one JSON object on stdout")


def executor_arguments(p: argparse.ArgumentParser) -> None:
    """Where the runs of a study go: ``--executor``, ``--workers``, ``--scheduler``, ``--cache``, ``--no-cache``."""
    g = p.add_argument_group("execution")
    g.add_argument("--executor", choices=("serial", "process", "dask"),
                   help="where the runs go (default: process, or dask with --scheduler)")
    g.add_argument("--workers", type=int, metavar="N", help="worker processes (default: all cores)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running dask scheduler, e.g. tcp://10.0.0.5:8786 (implies --executor dask)")
    g.add_argument("--cache", metavar="DIR", default=None,
                   help="run cache directory (default: .femmelan-cache in the current directory)")
    g.add_argument("--no-cache", action="store_true", help="neither read nor write the run cache")


def load(args):
    """The case of ``args.case`` with ``args.overrides``; a bad one is a :class:`UsageError`."""
    from ..case import CaseError, load_case

    try:
        return load_case(args.case, args.overrides)
    except CaseError as err:
        raise UsageError(str(err)) from None


def load_with_solver(args):
    """:func:`load` with ``--solver`` applied (``args.solver``: None keeps the case's)."""
    from ..case import CaseError

    case = load(args)
    if args.solver is not None and args.solver != case.solver.kind:
        try:
            case = case.with_values(solver={"kind": args.solver})
        except CaseError as err:
            raise UsageError(f"--solver {args.solver}: {err}") from None
    return case


def result_file(path):
    """The :class:`~femmelan.io.ResultFile` at ``path``; one that cannot be read is a :class:`UsageError`."""
    from ..io import ResultFileError, open_result

    try:
        return open_result(path)
    except ResultFileError as err:
        raise UsageError(str(err)) from None


def print_json(obj) -> None:
    """``obj`` as one line of JSON on stdout (numpy values as numbers and lists)."""
    from ..io import to_json

    print(to_json(obj))


_FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def save_figure(data: dict, path: Path | None, draw, **options) -> None:
    """Write ``draw()`` (a matplotlib figure) to ``path`` if given, and name it in ``data["figure"]``."""
    if path is not None:
        draw().savefig(path, **options)
        data["figure"] = str(path)


def figure_path(text: str | None, option: str) -> Path | None:
    """A figure path to write, checked before any work (suffix, existing folder)."""
    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() not in _FIGURE_SUFFIXES:
        raise UsageError(f"{option} {text!r} is not allowed: the figure must end in {', '.join(_FIGURE_SUFFIXES)}")
    if not path.parent.exists():
        raise UsageError(f"{option}: directory {str(path.parent)!r} does not exist")
    return path


def check_execution(args) -> str:
    """The executor kind of ``--executor``/``--scheduler``, with ``--workers`` and ``--points-per-round`` checked."""
    kind = args.executor or ("dask" if args.scheduler else "process")
    if args.scheduler and kind != "dask":
        raise UsageError(f"--scheduler needs --executor dask, not {kind}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers!r} is not allowed: must be >= 1")
    if getattr(args, "points_per_round", None) is not None and args.points_per_round < 1:
        raise UsageError(f"--points-per-round {args.points_per_round!r} is not allowed: must be >= 1")
    return kind


def run_cache(args):
    """The run cache of ``--cache``/``--no-cache`` (None: no cache)."""
    from ..studies.cache import DEFAULT_CACHE_DIR, RunCache

    if args.no_cache:
        if args.cache is not None:
            raise UsageError("--cache and --no-cache exclude each other")
        return None
    directory = Path(args.cache or DEFAULT_CACHE_DIR)
    if directory.exists() and not directory.is_dir():
        raise UsageError(f"--cache {str(directory)!r} is not a directory")
    return RunCache(directory)


def executor(kind: str, args):
    """The executor of ``kind`` with ``--workers`` and ``--scheduler`` (a missing dask is a usage error)."""
    from ..studies.executors import DaskMissingError, make_executor

    try:
        if kind == "dask":  # a missing extra is an input problem: one line, exit 2
            from ..studies.executors import _import_dask

            _import_dask()
    except DaskMissingError as err:
        raise UsageError(str(err)) from None
    return make_executor(kind, args.workers, args.scheduler)
