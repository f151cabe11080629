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

__all__ = ["Series", "series_of", "append_rows"]

#: bytes per chunk of a per-row dataset (whole rows; a row larger than this is one chunk).  No
#: compression: the float64 states, fields and ribbons gained 2–6 % from gzip (level 4 with
#: shuffle) in one-row chunks, and compressing them cost 70 % of a run's output time at
#: N = 64 (a 120 s run: 0.73 s of flushes against 2.1 s for the run without output)
CHUNK_BYTES = 16384


@dataclass(frozen=True)
class Series:
    """One per-row dataset: its path, the shape of one row, dtype, units and one of two
    getters; chunks of whole rows, about :data:`CHUNK_BYTES`, or one row each
    (``row_chunks``: the state a restart reads, so that its checksum covers that row
    alone), with Fletcher-32 checksums.

    ``block``: the values of a block of rows at once, (rows, *shape), from the rows alone
    (the writer computes them when it writes the block); or ``value``: one row's value,
    taken when the row is handed out (an observer's running state: ``/validity``,
    ``/checkpoint``)."""

    path: str
    shape: tuple[int, ...]
    dtype: Any
    units: str
    block: Callable[[Sequence[Row]], np.ndarray] | None = None
    value: Callable[[Row], Any] | None = None
    row_chunks: bool = False
    attrs: tuple[tuple[str, Any], ...] = ()

    def create(self, f: h5py.File) -> h5py.Dataset:
        row_bytes = np.dtype(self.dtype).itemsize * math.prod(self.shape)
        chunk_rows = 1 if self.row_chunks else max(1, min(1024, CHUNK_BYTES // row_bytes))
        ds = f.create_dataset(self.path, shape=(0, *self.shape), maxshape=(None, *self.shape), dtype=self.dtype,
                              chunks=(chunk_rows, *self.shape), fletcher32=True)
        ds.attrs["units"] = self.units
        ds.attrs.update(dict(self.attrs))
        return ds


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
        self._rows = None
        self._cache: dict[str, np.ndarray] = {}

    def block(self, rows: Sequence[Row]) -> dict[str, np.ndarray]:
        """The nodal fields (rows, n) by field name and the ribbon's points (rows, 2n, 3)
        and point data (rows, 2n) by dataset path, of the block ``rows``."""
        if self._rows is not rows:
            states = {name: np.stack([np.asarray(r.U if name == "U" else r.V) for r in rows]) for name in ("U", "V")}
            cache = {name: states[what][:, self.dofs[name]] for name, (what, _, _) in self.fields.items()}
            w, theta = cache["w"], cache["theta"]
            plus, minus = _xdmf.edge_deflections(w, theta, self.ell)
            cache.update({
                _xdmf.POINTS: _xdmf.ribbon_points(self.x, w, theta, self.ell),
                _xdmf.ATTRIBUTES["w"]: np.concatenate([w, w], axis=1),
                _xdmf.ATTRIBUTES["theta"]: np.concatenate([theta, theta], axis=1),
                _xdmf.ATTRIBUTES["deflection"]: np.concatenate([plus, minus], axis=1),
            })
            self._cache, self._rows = cache, rows
        return self._cache


def _stacked(get: Callable[[Row], Any]) -> Callable[[Sequence[Row]], np.ndarray]:
    """A :attr:`Series.block` that stacks one value per row."""
    return lambda rows: np.stack([np.asarray(get(r)) for r in rows])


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
        Series("/state/U", (n_dofs,), f64, "m, -, rad, rad/m per node", _stacked(lambda r: r.U), None, True, layout),
        Series("/state/V", (n_dofs,), f64, "m/s, 1/s, rad/s, rad/(m s) per node", _stacked(lambda r: r.V), None,
               True, layout),
        Series("/state/A", (n_dofs,), f64, "m/s^2, 1/s^2, rad/s^2, rad/(m s^2) per node",
               _stacked(lambda r: r.A if r.A is not None else nan), None, True, layout),
        Series("/modal/w", (projector.modes_w,), f64, "m", _stacked(lambda r: r.w_modal)),
        Series("/modal/theta", (projector.modes_theta,), f64, "rad", _stacked(lambda r: r.theta_modal)),
    ]
    series += [Series(f"/energy/{term}", (), f64, "J", _stacked(lambda r, term=term: r.energy[term]))
               for term in (*_energy_terms(run.model), "total", *FLOW_TERMS)]
    if fields:
        series += [Series(f"/fields/{name}", (n,), f64, units, lambda rows, name=name: values.block(rows)[name])
                   for name, (_, _, units) in values.fields.items()]
    if xdmf:
        units = {_xdmf.POINTS: "m", **{path: {"w": "m", "theta": "rad", "deflection": "m"}[name]
                                       for name, path in _xdmf.ATTRIBUTES.items()}}
        series += [Series(path, (2 * n, 3) if path == _xdmf.POINTS else (2 * n,), f64, unit,
                          lambda rows, path=path: values.block(rows)[path])
                   for path, unit in units.items()]
    for source in row_data:
        series += [Series(path, shape, dtype, units,
                          value=lambda r, path=path, source=source: source.row_values()[path])
                   for path, (shape, dtype, units) in source.row_columns().items()]
    if checkpoint is not None:
        cp = _CheckpointValues(checkpoint)
        for name, value in checkpoint().items():
            value = np.asarray(value)
            series.append(Series(f"/checkpoint/{name}", value.shape, value.dtype, CHECKPOINT_UNITS.get(name, "-"),
                                 value=lambda r, name=name: cp.get(r, name)))
    series += [Series("/step", (), np.int64, "-", _stacked(lambda r: r.step)),
               Series("/time", (), f64, "s", _stacked(lambda r: r.t))]
    return series
