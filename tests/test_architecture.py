"""The layer order of femmelan's packages (DESIGN.md), read from the source with ``ast``.

Every import of a femmelan module (absolute or relative, at module level or inside a
function) is an edge of the import graph.  The tests fail on an import that goes up the
layer order, on any cycle between modules or between packages, and on a module over
:data:`MAX_LINES` lines whose first docstring does not say why it must be one module.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "femmelan"

#: the layer of each top-level module or package of femmelan, lowest first; imports go down only
LAYERS = {
    "_version": 0, "defaults": 0, "bridge": 0, "case": 0, "case_mesh": 0, "case_arrays": 0, "actions": 0, "initial": 0,
    "criterion": 0,
    "fem": 1, "banded": 1, "banded_pivots": 1, "linalg": 1,
    "model": 2,
    "integrators": 3, "modal": 3,
    "monitors": 4, "io": 4,
    "simulation": 5, "runners": 5,
    "stability": 6, "static": 6,
    "studies": 7,
    "plot": 8, "cli": 8,
}
#: modules outside the layers: the package root, ``python -m femmelan``, the compile cache set-up
EXEMPT = {"femmelan", "femmelan.__main__", "femmelan._jit_cache"}
#: upward imports with their reason: known debts, listed so that no other one can hide
ALLOWED_UPWARD = {
    ("femmelan.case", "femmelan.integrators"): (
        "load_case checks the [time] section with the schemes' own checks (scheme name, gamma, beta, "
        "rho_inf, Newton settings), so that bad input stops before any work; the checks belong to the schemes"),
}
MAX_LINES = 400
#: the first docstring of a longer module says why it must be one, e.g. "It is one module because ..."
WHY_ONE_MODULE = re.compile(r"\bone module\b[^.]*\bbecause\b|\bbecause\b[^.]*\bone module\b", re.IGNORECASE)


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of femmelan (a package is its ``__init__``)."""
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The femmelan module that ``import name`` loads last (a package's ``__init__`` if
    ``name`` is an attribute of it), or None outside femmelan."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _ancestors(module: str) -> list[str]:
    """The packages that hold ``module``, outermost first (``femmelan``, ``femmelan.io``, …)."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _imports(module: str) -> set[str]:
    """The femmelan modules ``module`` imports, anywhere in its source (function bodies too).

    ``import a.b.c`` and ``from a.b import c`` run the ``__init__`` of ``a.b`` too; a
    module's own enclosing packages are not counted for that (Python initializes them
    before the module anyway), only when it takes a name defined in one of them.
    """
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    own = set(_ancestors(module))
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets = [_resolve(alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            origin = _resolve(origin)
            if origin is None:
                continue
            names = [f"{origin}.{alias.name}" for alias in node.names]
            targets = [name if name in MODULES else origin for name in names]  # a submodule or a name of origin
        else:
            continue
        for target in filter(None, targets):
            found.update(p for p in _ancestors(target) if p not in own)
            if target != module:
                found.add(target)
    return found


GRAPH = {module: _imports(module) for module in MODULES}


def _top(module: str) -> str:
    return module.split(".")[1] if "." in module else module


def _layer(module: str) -> int | None:
    return None if module in EXEMPT else LAYERS.get(_top(module))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_sees_relative_absolute_and_function_level_imports():
    """The reader itself, on modules whose imports are known."""
    assert "femmelan.io" in GRAPH["femmelan.simulation"]  # ``from .io import HDF5Writer`` inside simulate
    assert "femmelan.integrators" in GRAPH["femmelan.case"]  # ``from .integrators import SCHEMES``, in a function
    assert "femmelan.runners.base" in GRAPH["femmelan.runners.fe"]  # ``from .base import``
    assert "femmelan.runners" not in GRAPH["femmelan.runners.fe"]  # its own package: initialized first anyway
    assert "femmelan.cli.main" in GRAPH["femmelan.cli"]  # ``from .main import main``
    assert {"femmelan.cli.run", "femmelan.cli.studies"} <= GRAPH["femmelan.cli.main"]  # ``from . import run``
    assert {"femmelan.monitors", "femmelan.monitors.base"} <= GRAPH["femmelan.io.writer"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_every_module_has_a_layer():
    missing = sorted(m for m in MODULES if _layer(m) is None and m not in EXEMPT)
    assert not missing, f"modules without a layer in LAYERS (add them, DESIGN.md): {missing}"


def _upward() -> list[tuple[str, str]]:
    return [(src, dst) for src, targets in GRAPH.items() for dst in sorted(targets)
            if _layer(src) is not None and _layer(dst) is not None and _layer(dst) > _layer(src)]


def test_imports_only_go_down():
    upward = [f"{src} (layer {_layer(src)}) imports {dst} (layer {_layer(dst)})"
              for src, dst in _upward() if (src, dst) not in ALLOWED_UPWARD]
    assert not upward, "imports up the layer order:\n" + "\n".join(upward)


def test_every_allowed_upward_import_still_exists():
    """An exception that the code no longer needs is removed from :data:`ALLOWED_UPWARD`."""
    stale = sorted(set(ALLOWED_UPWARD) - set(_upward()))
    assert not stale, f"ALLOWED_UPWARD lists imports that no longer exist: {stale}"


def test_no_cycle_between_modules():
    cycles = _cycles(GRAPH)
    assert not cycles, f"import cycles between modules: {cycles}"


def test_no_cycle_between_packages():
    """Modules grouped by their top-level package or module (``femmelan.io``, ``femmelan.case``)."""
    packages: dict[str, set[str]] = {}
    for src, targets in GRAPH.items():
        group = ".".join(src.split(".")[:2])
        packages.setdefault(group, set()).update(".".join(t.split(".")[:2]) for t in targets)
        packages[group].discard(group)
    cycles = _cycles(packages)
    assert not cycles, f"import cycles between packages: {cycles}"


def test_long_modules_say_why_they_are_one():
    long = []
    for module, path in MODULES.items():
        source = path.read_text(encoding="utf-8")
        n = source.count("\n")
        doc = ast.get_docstring(ast.parse(source)) or ""
        if n > MAX_LINES and not WHY_ONE_MODULE.search(doc):
            long.append(f"{module}: {n} lines")
    assert not long, (f"modules over {MAX_LINES} lines without a sentence in the first docstring saying why "
                      "they must be one module ('... one module because ...'):\n" + "\n".join(long))


def test_a_finite_element_run_does_not_import_the_modal_integrators_nor_the_studies(tmp_path):
    """``femmelan run`` of the FE Tacoma case in a fresh interpreter leaves ``scipy.integrate``
    (about 0.2 s of a process's start), the modal integrators and the studies and analyses
    (about 60 ms: the parsers take their defaults from :mod:`femmelan.defaults`) unimported;
    a modal run of the same case imports the modal integrators (the check sees them when they
    are there)."""
    import subprocess
    import sys

    case = PACKAGE.parent / "cases" / "tacoma.toml"
    script = """
import sys
from femmelan.cli import main
args = ["run", {case!r}, "-o", {out!r}, "--no-progress", "--set", "time.t_end=0.02", "--set", "mesh.elements=8"]
assert main(args + {extra!r}) == 0
print(sorted(m for m in ("scipy.integrate", "femmelan.modal.solver", "femmelan.modal.dop853") if m in sys.modules))
print(sorted(m for m in sys.modules if m.startswith(("femmelan.studies", "femmelan.stability", "femmelan.static"))))
"""
    imported = {}
    for kind, extra in (("fe", []), ("modal", ["--set", "solver.kind=modal"])):
        code = script.format(case=str(case), out=str(tmp_path / f"{kind}.h5"), extra=extra)
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        imported[kind], analyses = done.stdout.strip().splitlines()[-2:]
        assert analyses == "[]", kind
    assert imported["fe"] == "[]"
    assert imported["modal"] == "['femmelan.modal.dop853', 'femmelan.modal.solver', 'scipy.integrate']"
