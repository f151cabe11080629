"""The HDF5 writer: an observer of the state stream that appends one row per output time.

The layout of the file is in :mod:`femmelan.io.layout`, its per-row datasets in
:mod:`femmelan.io.series`.  Every output row holds the whole state (``U``, ``V``, ``A``,
``/step``, ``/time``) and, for finite-element runs, ``/checkpoint``; a writer made with
``resume=`` (a :class:`~femmelan.io.reader.Checkpoint`) truncates the file to that row (and
``/rejections`` to the steps up to it) and appends from there.  Per-row datasets carry
Fletcher-32 checksums, so corrupted chunks fail to read instead of returning wrong numbers.

Replacing (``overwrite=True``): the new file is created under a temporary name beside
the target (``.<name>.<pid>.tmp``) with its static content and then renamed over the
target with :func:`os.replace`, before the first row: a reader finds the old file or a
valid new one, never a missing or half-initialized file, and from the first row on the
file on disk is the run's own (crash safety and restarts as for a new file).

Output that costs next to nothing: rows are kept in memory and written in blocks, one
``set_extent`` + write per dataset per block; the file is flushed and the XDMF index
rewritten at most once per ``flush_interval`` seconds of wall-clock time (and at the end,
on failure, on an interrupt or a signal, since :meth:`HDF5Writer.finish` always runs).
The index is rewritten whole (every grid names the datasets' current row count), so its
rewrite grows with the rows (~5–8 µs a row: 90 ms at 12 000 rows, where a 1200-s run at
N = 64 spent 10.6 % of its wall time on 14 of them): one that took over
:data:`INDEX_QUICK` seconds is redone only after :data:`INDEX_SPACING` times its duration
(at most 2 % of the run), and always by :meth:`~HDF5Writer.finish`; until then, after a
SIGKILL, it may list fewer rows than the file holds (``--restart`` rewrites it whole).
The blocks of the cadence are written by a background thread (:class:`BlockThread`, one
block at a time; the run's compiled time loop releases the GIL, so the writing overlaps
the stepping on another core); :meth:`HDF5Writer.flush`, :meth:`~HDF5Writer.finish` and
``flush_interval = 0`` write in the caller's thread, after the block in flight.  The file's
content is the same either way (the block's values are taken when each row is handed out).
Crash safety: a block is written dataset by dataset with ``/time`` last and then
``flush()``, in the default (earliest) HDF5 file format without SWMR, so a file whose
writer was killed opens normally and holds every flushed row: a SIGKILL loses at most
the rows of the last ``flush_interval`` seconds, and the reader counts only rows present
in every dataset (a restart continues from the last complete one).
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Callable

import h5py
import numpy as np

from ..bridge import PARAMETERS
from ..monitors.base import Observer, Row, RunInfo
from . import xdmf as _xdmf
from .block_thread import BlockThread
from .layout import REJECTION_COLUMNS, OutputExistsError, ResultFileError
from .provenance import now, to_json, versions
from .series import RowBuffer, Series, append_rows, series_of

logger = logging.getLogger(__name__)

__all__ = ["HDF5Writer", "INDEX_QUICK", "INDEX_SPACING"]

#: an XDMF index rewritten within this many seconds is rewritten with every block
INDEX_QUICK = 0.01
#: a slower one waits this many times its last rewrite's duration (its share of the run's wall time: 1/50)
INDEX_SPACING = 50.0


def _exists(path: Path) -> OutputExistsError:
    return OutputExistsError(f"output file '{path}' already exists; pass --force (overwrite=True) to replace it")


def _siblings(path: Path, xdmf: bool) -> list[Path]:
    return [path, path.with_suffix(".xdmf")] if xdmf else [path]


class HDF5Writer(Observer):
    """Write the output rows of a run to an HDF5 file (and an XDMF index beside it).

    Parameters
    ----------
    path : the ``.h5`` file; the XDMF index is ``path`` with the suffix ``.xdmf``.
    xdmf : write the XDMF index and the ribbon datasets it refers to.
    fields : store the nodal fields under ``/fields``.
    overwrite : replace existing output (atomically, see the module docstring); otherwise
        :class:`OutputExistsError` is raised here, before any work starts.
    resume : a :class:`Checkpoint` of ``path``: continue that file from its row instead
        of creating one.
    flush_interval : wall-clock seconds between writes of the buffered rows (flush and
        XDMF index included); 0 writes and flushes every row.

    ``checkpoint`` (attribute, set before ``start``): a callable returning the run's
    running state as {name: array of fixed shape}, stored with every row in ``/checkpoint``.
    ``row_data`` (attribute, filled before ``start``): observers updated before the writer
    with ``row_columns()`` ({path: (row shape, dtype, units)}, known after their ``start``)
    and ``row_values()`` ({path: value} of the row just handed out), e.g. ``/validity``.
    """

    every_step = False

    def __init__(self, path: str | Path, *, xdmf: bool = True, fields: bool = True, overwrite: bool = False,
                 resume=None, flush_interval: float = 1.0):
        self.path = Path(path)
        if self.path.suffix.lower() == ".xdmf":
            raise ValueError(f"output '{self.path}': name the HDF5 file (e.g. '{self.path.with_suffix('.h5')}'); "
                             "the .xdmf index is written beside it")
        self.xdmf, self.fields, self.overwrite = bool(xdmf), bool(fields), bool(overwrite)
        self.resume = resume
        if not overwrite and resume is None:
            self._refuse_existing()
        self.checkpoint: Callable[[], dict[str, np.ndarray]] | None = None
        self.row_data: list = []
        self._file: h5py.File | None = None
        self._series: list[tuple[Series, h5py.Dataset]] = []
        self._rejections: dict[str, h5py.Dataset] = {}
        self._index: _xdmf.XdmfIndex | None = None
        self.n_rows = 0
        self.flush_interval = float(flush_interval)
        self._pending: RowBuffer | None = None  # the rows not yet handed to the file (made at start)
        self._last_flush = -math.inf  # the first row goes to disk at once
        self._thread: BlockThread | None = None  # writes the cadence's blocks (started with the file)
        # the last index rewrite: its duration and end [s], the rows it listed
        self._index_cost, self._index_written, self._index_rows = 0.0, -math.inf, 0

    def _refuse_existing(self) -> None:
        for p in _siblings(self.path, self.xdmf):
            if p.exists():
                raise _exists(p)

    @property
    def xdmf_path(self) -> Path:
        return self.path.with_suffix(".xdmf")

    # ----- observer hooks -----
    def start(self, run: RunInfo) -> None:
        """Create the file with its static content (or reopen it to resume); nothing is
        deleted or replaced unless ``overwrite``."""
        if self.resume is not None:
            self._start_resumed(run)
            return
        if not self.overwrite:
            self._refuse_existing()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        target = self.path
        if self.overwrite:  # build the new file beside the old one, then rename it over
            target = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            f = h5py.File(target, "w" if self.overwrite else "w-")
        except FileExistsError:
            raise _exists(self.path) from None
        try:
            self._write_static(f, run)
            layout = series_of(run, self.fields, self.xdmf, self.checkpoint, self.row_data)
            groups: dict[str, h5py.Group] = {}
            self._series = [(s, s.create(f, groups)) for s in layout]
            self._pending = RowBuffer(layout)
            for group, n_modes in (("w", run.projector.modes_w), ("theta", run.projector.modes_theta)):
                f["modal"][group].attrs["k"] = np.arange(1, n_modes + 1, dtype=np.int64)
            self._create_rejections(f)
            f.flush()
            if self.overwrite:
                if self.xdmf:  # an empty index first: the old one must not describe the new file
                    _xdmf.XdmfIndex(self.xdmf_path, self.path.name, run.model.space.n_nodes).write()
                else:
                    self.xdmf_path.unlink(missing_ok=True)
                os.replace(target, self.path)
        except BaseException:
            f.close()
            if target != self.path:
                target.unlink(missing_ok=True)
            raise
        self._file = f
        if self.xdmf:
            self._index = _xdmf.XdmfIndex(self.xdmf_path, self.path.name, run.model.space.n_nodes)
        logger.info("writing %s%s", self.path, f" and {self.xdmf_path.name}" if self.xdmf else "")

    def _create_rejections(self, f: h5py.File) -> None:
        group = f.create_group("rejections")
        group.attrs["description"] = ("time steps Newton could not complete (retried as two half steps): "
                                      "the output-grid step being computed, start t and size dt of the "
                                      "rejected step, Newton iterations, last relative residual, reason")
        for name, (dtype, units) in REJECTION_COLUMNS.items():
            ds = group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))
            ds.attrs["units"] = units
            self._rejections[name] = ds

    def _start_resumed(self, run: RunInfo) -> None:
        """Reopen the file of ``resume``, drop everything after its row, and go on from there."""
        cp = self.resume
        try:
            f = h5py.File(self.path, "r+")
        except OSError as err:
            raise ResultFileError(f"result file '{self.path}' cannot be opened for appending: "
                                  f"{' '.join(str(err).split())}") from None
        try:
            rows = cp.row + 1
            series = []
            for s in series_of(run, self.fields, self.xdmf, self.checkpoint, self.row_data):
                ds = f.get(s.path)
                if not isinstance(ds, h5py.Dataset) or ds.shape[1:] != s.shape or ds.maxshape[0] is not None:
                    raise ResultFileError(f"result file '{self.path}' cannot be continued: dataset {s.path} is "
                                          f"missing or not of the shape this case writes (rows, {s.shape})")
                series.append((s, ds))
            for _, ds in series:
                ds.resize(rows, axis=0)
            if "rejections" not in f:
                self._create_rejections(f)
            else:
                for name in REJECTION_COLUMNS:
                    ds = f["rejections"].get(name)
                    if not isinstance(ds, h5py.Dataset):
                        raise ResultFileError(f"result file '{self.path}' cannot be continued: "
                                              f"/rejections/{name} is missing")
                    ds.resize(len(cp.rejections), axis=0)
                    self._rejections[name] = ds
            times = f["time"][:rows]
            f.attrs["status"] = "running"
            f.attrs["summary"] = "{}"
            f.attrs["restarts"] = int(f.attrs.get("restarts", 0)) + 1
            f.attrs["restarted"] = now()
            history = json.loads(f.attrs.get("restart_history", "[]"))
            history.append({"time": now(), "from_step": int(cp.step), "t_end": float(run.case.time.t_end),
                            "previous_status": str(cp.status)})
            f.attrs["restart_history"] = to_json(history)
            f.attrs["case"] = run.case.to_json()  # an extension's later t_end (else unchanged)
            f.attrs["n_steps"] = int(run.n_steps)
            f.flush()
        except BaseException:
            f.close()
            raise
        self._file, self._series, self.n_rows = f, series, rows
        self._pending = RowBuffer([s for s, _ in series])
        if self.xdmf:
            self._index = _xdmf.XdmfIndex(self.xdmf_path, self.path.name, run.model.space.n_nodes)
            self._index.extend(times)
            self._index_rows = self._index.n_rows
        logger.info("continuing %s after row %d (step %d)", self.path, cp.row, cp.step)

    def update(self, state, row: Row | None) -> bool:
        """Buffer ``row`` (if any: its values, and those observers hold only now, copied
        into the :class:`RowBuffer`); write the buffer when ``flush_interval`` has passed."""
        if row is not None and self._file is not None:
            self._pending.add(row)
            if self.flush_interval <= 0.0:
                self.flush(final=False)
            elif time.monotonic() - self._last_flush >= self.flush_interval and self._hand_off():
                self._last_flush = time.monotonic()
        return False

    def _hand_off(self) -> bool:
        """Give the buffered rows to the background thread if it is idle (else they wait
        for the next row); False if it was busy.  Re-raises the thread's error, if any."""
        if self._thread is None:
            self._thread = BlockThread(self._write_block, name=f"femmelan-writer-{self.path.name}")
        if not self._thread.submit(self._pending):
            return False
        self._pending = self._pending.emptied()
        return True

    def flush(self, final: bool = True) -> None:
        """Write the buffered rows (each dataset's block at once, ``/time`` last), flush the
        file, rewrite the XDMF index (``final``: whatever it cost last time); in this thread,
        after the block in flight (if any)."""
        if self._file is None:
            return
        if self._thread is not None:
            self._thread.wait()
        pending, self._pending = self._pending, self._pending.emptied()
        self._write_block(pending, final)
        self._last_flush = time.monotonic()

    def _write_block(self, pending: RowBuffer, final: bool = False) -> None:
        """Append the rows of ``pending`` (each dataset's block at once, ``/time`` last),
        flush the file and add the rows to the XDMF index, rewritten if ``final``, if it is
        quick or if it is due (:data:`INDEX_QUICK`, :data:`INDEX_SPACING`)."""
        if len(pending):
            for series, ds in self._series:
                append_rows(ds, pending.block(series))
            self.n_rows += len(pending)
        self._file.flush()
        if self._index is None:
            return
        if len(pending):
            self._index.extend(pending.column("/time").tolist(), write=False)
        start = time.monotonic()
        due = final or self._index_cost < INDEX_QUICK or start - self._index_written >= INDEX_SPACING * self._index_cost
        if due and self._index.n_rows != self._index_rows:  # rows the file on disk does not list yet
            self._index.write()
            self._index_written, self._index_rows = time.monotonic(), self._index.n_rows
            self._index_cost = self._index_written - start

    def rejected(self, rejection) -> None:
        """Append a :class:`~femmelan.runners.Rejection` to ``/rejections`` (flushed with the next block)."""
        if self._file is None:
            return
        for name, ds in self._rejections.items():  # "step" first: a partial entry is dropped on resume
            k = ds.shape[0]
            ds.resize(k + 1, axis=0)
            value = getattr(rejection, name)
            ds[k] = value.encode()[: ds.dtype.itemsize] if isinstance(value, str) else value

    def finish(self, status: str, summary: dict) -> None:
        """Record ``status`` and ``summary`` (JSON) and close the file."""
        f = self._file
        if f is None:
            return
        try:
            self.flush()
            f.attrs["status"] = str(status)
            f.attrs["summary"] = to_json(summary)
            f.attrs["finished"] = now()
            f.flush()
        finally:
            if self._thread is not None:
                self._thread.stop()
            f.close()
            self._file = None
        logger.info("closed %s: %s, %d rows", self.path, status, self.n_rows)

    # ----- static content -----
    def _write_static(self, f: h5py.File, run: RunInfo) -> None:
        case, space = run.case, run.model.space
        f.attrs.update(versions())
        f.attrs.update({"case": case.to_json(), "solver": case.solver.kind, "status": "running", "summary": "{}",
                        "created": now(), "dt": float(run.dt), "n_steps": int(run.n_steps),
                        "output_every": int(run.output_every)})
        x = f.create_dataset("/mesh/x", data=np.asarray(space.nodes, dtype=np.float64), dtype=np.float64)
        x.attrs["units"] = "m"
        if self.xdmf:
            cells = f.create_dataset(_xdmf.CELLS, data=_xdmf.ribbon_cells(space.n_elements), dtype=np.int64)
            cells.attrs["units"] = "-"
        bridge = f.create_group("bridge")
        quantities = {name: (value, PARAMETERS[name][0]) for name, value in case.bridge.as_dict().items()}
        quantities.update(case.bridge.derived())
        for name, (value, unit) in quantities.items():
            bridge.attrs[name] = float(value)
            bridge.attrs[f"units/{name}"] = unit
        bridge.attrs["derived"] = list(case.bridge.derived())
