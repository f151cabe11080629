"""The per-row datasets of a result file (:mod:`femmelan.io.layout`): what each holds, how
one row is computed from a :class:`~femmelan.monitors.base.Row`, how rows are appended."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import h5py
import numpy as np
from h5py import h5s

from ..model import ENERGY_TERMS
from ..monitors.energy import FLOW_TERMS
from ..monitors.base import Row, RunInfo
from . import xdmf as _xdmf
from .layout import CABLE_FIELDS, CHECKPOINT_UNITS, FIELDS

__all__ = ["Series", "RowBuffer", "series_of", "append_rows"]

#: bytes per chunk of a per-row dataset (whole rows; a row larger than this is one chunk).  No
#: compression: the float64 states, fields and ribbons gained 2–6 % from gzip (level 4 with
#: shuffle) in one-row chunks, and compressing them cost 70 % of a run's output time at
#: N = 64 (a 120 s run: 0.73 s of flushes against 2.1 s for the run without output)
CHUNK_BYTES = 16384


@dataclass(frozen=True)
class Series:
    """One per-row dataset: its path, the shape of one row, dtype, units and one of two
    sources; chunks of whole rows, about :data:`CHUNK_BYTES`, or one row each
    (``row_chunks``: the state a restart reads, so that its checksum covers that row
    alone), with Fletcher-32 checksums.

    ``get``: one row's value, taken when the row is handed out (from the :class:`Row`, or
    an observer's running state: ``/validity``, ``/checkpoint``) into a :class:`RowBuffer`;
    or ``derive``: the values of a block of rows at once, (rows, *shape), computed from the
    buffer's columns when the block is written (nodal fields and ribbon from ``/state``)."""

    path: str
    shape: tuple[int, ...]
    dtype: Any
    units: str
    get: Callable[[Row], Any] | None = None
    derive: Callable[["RowBuffer"], np.ndarray] | None = None
    row_chunks: bool = False
    attrs: tuple[tuple[str, Any], ...] = ()

    def create(self, f: h5py.File, groups: dict[str, h5py.Group] | None = None) -> h5py.Dataset:
        """The empty dataset in ``f``; ``groups`` caches the parent groups by path across calls
        (h5py looks a path's parent up, or creates it, on every ``create_dataset``)."""
        row_bytes = np.dtype(self.dtype).itemsize * math.prod(self.shape)
        chunk_rows = 1 if self.row_chunks else max(1, min(1024, CHUNK_BYTES // row_bytes))
        parent, _, name = self.path.rpartition("/")  # "" for a top-level name without a slash
        groups = {} if groups is None else groups
        if parent not in groups:
            groups[parent] = f.require_group(parent or "/")
        ds = groups[parent].create_dataset(name, shape=(0, *self.shape), maxshape=(None, *self.shape),
                                           dtype=self.dtype, chunks=(chunk_rows, *self.shape), fletcher32=True)
        ds.attrs["units"] = self.units
        ds.attrs.update(dict(self.attrs))
        return ds


class RowBuffer:
    """Output rows held in memory until they are written: one array per :class:`Series`
    with a ``get`` (rows as they come, grown by doubling), the derived ones computed per
    block (:meth:`block`).  A value is copied into its column when the row is added, so
    that later changes of the row's arrays (an observer reusing them) do not reach it."""

    def __init__(self, series: Sequence[Series], capacity: int = 16):
        self._taken = [s for s in series if s.get is not None]
        self.columns = {s.path: np.empty((capacity, *s.shape), dtype=s.dtype) for s in self._taken}
        self.capacity = capacity
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def emptied(self) -> "RowBuffer":
        """A new, empty buffer for the same series with this one's capacity (the blocks of a
        flush cadence are alike: the next one need not grow again; ``np.empty`` touches no page)."""
        return RowBuffer(self._taken, self.capacity)

    def add(self, row: Row) -> None:
        """Take the values of ``row``."""
        k = self.n
        if k == self.capacity:
            self.capacity *= 2
            self.columns = {path: np.concatenate([c, np.empty_like(c)]) for path, c in self.columns.items()}
        for s, column in zip(self._taken, self.columns.values()):  # the columns are in the order of _taken
            column[k] = s.get(row)
        self.n = k + 1

    def column(self, path: str) -> np.ndarray:
        """The values of the rows taken so far, (rows, *shape)."""
        return self.columns[path][: self.n]

    def block(self, series: Series) -> np.ndarray:
        """The values of ``series`` for the rows taken so far, (rows, *shape)."""
        return self.column(series.path) if series.get is not None else series.derive(self)


def append_rows(ds: h5py.Dataset, rows: np.ndarray) -> None:
    """Grow ``ds`` by ``len(rows)`` rows and write them (h5py's low-level API: ~5x faster
    than ``resize`` + ``ds[k:] = rows``, which matters at ~25 datasets per block)."""
    k, *shape = ds.shape
    block = np.ascontiguousarray(rows, dtype=ds.dtype).reshape(-1, *shape)
    ds.id.set_extent((k + block.shape[0], *shape))
    target = ds.id.get_space()
    target.select_hyperslab((k, *[0] * len(shape)), block.shape)
    ds.id.write(h5s.create_simple(block.shape), target, block)


class _BlockValues:
    """Derived arrays (nodal fields, ribbon) of a block of rows, computed once per block."""

    def __init__(self, run: RunInfo):
        space = run.model.space
        self.ell = float(run.case.bridge.ell)
        self.x = np.asarray(space.nodes, dtype=float)
        self.fields = _fields_of(space)
        self.dofs = {name: space.dofs(dof) for name, (_, dof, _) in self.fields.items()}
        self._key = None
        self._cache: dict[str, np.ndarray] = {}

    def block(self, rows: RowBuffer) -> dict[str, np.ndarray]:
        """The nodal fields (rows, n) by field name and the ribbon's points (rows, 2n, 3)
        and point data (rows, 2n) by dataset path, of the rows of ``rows``."""
        if self._key != (id(rows), rows.n):
            states = {name: rows.column(f"/state/{name}") for name in ("U", "V")}
            cache = {name: states[what][:, self.dofs[name]] for name, (what, _, _) in self.fields.items()}
            w, theta = cache["w"], cache["theta"]
            plus, minus = _xdmf.edge_deflections(w, theta, self.ell)
            cache.update({
                _xdmf.POINTS: _xdmf.ribbon_points(self.x, w, theta, self.ell),
                _xdmf.ATTRIBUTES["w"]: np.concatenate([w, w], axis=1),
                _xdmf.ATTRIBUTES["theta"]: np.concatenate([theta, theta], axis=1),
                _xdmf.ATTRIBUTES["deflection"]: np.concatenate([plus, minus], axis=1),
            })
            self._cache, self._key = cache, (id(rows), rows.n)
        return self._cache


def _fields_of(space) -> dict[str, tuple[str, str, str]]:
    """The nodal fields written for a space: :data:`FIELDS`, and the cables' if it has them."""
    return {**FIELDS, **{k: v for k, v in CABLE_FIELDS.items() if k in space.fields}}


def _dof_names(space) -> list[str]:
    """The DOF names of one node in DOF order (attribute ``dof_names`` of ``/state/U``)."""
    return [n for f in space.fields for n in (f, f + "_x")]


def _energy_terms(model) -> tuple[str, ...]:
    """The energy terms of the rows: MODEL.md §2's and the model's own (e.g. "hanger")."""
    own = getattr(model, "energy_names", ())
    return (*ENERGY_TERMS, *[n for n in own if n not in ENERGY_TERMS])


class _CheckpointValues:
    """The values of a checkpoint provider, fetched once per row."""

    def __init__(self, provider: Callable[[], dict[str, np.ndarray]]):
        self.provider = provider
        self._row: Row | None = None
        self._values: dict[str, np.ndarray] = {}

    def get(self, row: Row, name: str) -> np.ndarray:
        if self._row is not row:
            self._values = self.provider()
            self._row = row
        return self._values[name]


def series_of(run: RunInfo, fields: bool, xdmf: bool,
              checkpoint: Callable[[], dict[str, np.ndarray]] | None = None, row_data=()) -> list[Series]:
    """The per-row datasets of a run, in writing order (``/time`` last: it marks a complete row);
    ``row_data``: sources of more per-row datasets (``row_columns()``, ``row_values()``, e.g.
    the validity monitor's ``/validity``)."""
    space, projector = run.model.space, run.projector
    n, n_dofs = space.n_nodes, space.n_dofs
    values = _BlockValues(run)
    f64 = np.float64
    layout = (("dof_names", _dof_names(space)),)
    nan = np.full(n_dofs, math.nan)
    series = [
        Series("/state/U", (n_dofs,), f64, "m, -, rad, rad/m per node", lambda r: r.U, None, True, layout),
        Series("/state/V", (n_dofs,), f64, "m/s, 1/s, rad/s, rad/(m s) per node", lambda r: r.V, None, True,
               layout),
        Series("/state/A", (n_dofs,), f64, "m/s^2, 1/s^2, rad/s^2, rad/(m s^2) per node",
               lambda r: r.A if r.A is not None else nan, None, True, layout),
        Series("/modal/w", (projector.modes_w,), f64, "m", lambda r: r.w_modal),
        Series("/modal/theta", (projector.modes_theta,), f64, "rad", lambda r: r.theta_modal),
    ]
    series += [Series(f"/energy/{term}", (), f64, "J", lambda r, term=term: r.energy[term])
               for term in (*_energy_terms(run.model), "total", *FLOW_TERMS)]
    if fields:
        series += [Series(f"/fields/{name}", (n,), f64, units, derive=lambda rows, name=name: values.block(rows)[name])
                   for name, (_, _, units) in values.fields.items()]
    if xdmf:
        units = {_xdmf.POINTS: "m", **{path: {"w": "m", "theta": "rad", "deflection": "m"}[name]
                                       for name, path in _xdmf.ATTRIBUTES.items()}}
        series += [Series(path, (2 * n, 3) if path == _xdmf.POINTS else (2 * n,), f64, unit,
                          derive=lambda rows, path=path: values.block(rows)[path])
                   for path, unit in units.items()]
    for source in row_data:
        series += [Series(path, shape, dtype, units,
                          get=lambda r, path=path, source=source: source.row_values()[path])
                   for path, (shape, dtype, units) in source.row_columns().items()]
    if checkpoint is not None:
        cp = _CheckpointValues(checkpoint)
        for name, value in checkpoint().items():
            value = np.asarray(value)
            series.append(Series(f"/checkpoint/{name}", value.shape, value.dtype, CHECKPOINT_UNITS.get(name, "-"),
                                 get=lambda r, name=name: cp.get(r, name)))
    series += [Series("/step", (), np.int64, "-", lambda r: r.step), Series("/time", (), f64, "s", lambda r: r.t)]
    return series
