"""An XDMF 3 index over the HDF5 result file, so that ParaView can show the deck.

The deck is drawn as a ribbon: its two edges at ``y = ±ℓ`` are polylines over the
nodes, joined by one quadrilateral per element.  With ``w`` positive downward, the
edge at ``y = ±ℓ`` sits at the height

    z± = -(w ± ℓ sin θ)     [m],

so ``z`` points up and ``x`` runs along the span.  Ribbon point ``i`` (``0 <= i < n``)
is node ``i`` on the edge ``y = +ℓ``, point ``n + i`` the same node on ``y = -ℓ``.

:class:`XdmfIndex` keeps one ``Uniform`` grid per output row inside a temporal
``Collection`` grid.  Every grid reads its geometry and point attributes as
HyperSlabs (row ``k``) of datasets that grow by one row per output time, and the
index is rewritten atomically (temporary file + :func:`os.replace`) after every
row, so a crash leaves an index that matches the rows already flushed to HDF5.
The HDF5 file is referenced by its basename: keep the two files side by side.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Sequence

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["XdmfIndex", "ribbon_cells", "ribbon_points", "edge_deflections"]

#: HDF5 paths of the datasets the index refers to
CELLS = "/mesh/ribbon_cells"
POINTS = "/xdmf/ribbon_points"
#: point attributes shown in ParaView: name -> HDF5 dataset of shape (rows, 2n)
ATTRIBUTES = {"w": "/xdmf/w", "theta": "/xdmf/theta", "deflection": "/xdmf/deflection"}

_ROWS = "@ROWS@"  # placeholder for the current number of rows in the HDF5 datasets


def edge_deflections(w: np.ndarray, theta: np.ndarray, ell: float) -> tuple[np.ndarray, np.ndarray]:
    """Downward deflections ``w ± ℓ sin θ`` [m] of the edges at ``y = +ℓ`` and ``y = -ℓ``.

    ``w`` [m] and ``theta`` [rad] are nodal values (any matching shapes), ``ell`` the
    deck half width ℓ [m].
    """
    lift = ell * np.sin(theta)
    return w + lift, w - lift


def ribbon_cells(n_elements: int) -> np.ndarray:
    """Quadrilateral connectivity (n_elements, 4) of the ribbon, counterclockwise seen from +z."""
    i = np.arange(n_elements)
    n = n_elements + 1
    return np.stack([n + i, n + i + 1, i + 1, i], axis=1).astype(np.int64)


def ribbon_points(x: np.ndarray, w: np.ndarray, theta: np.ndarray, ell: float) -> np.ndarray:
    """Ribbon coordinates (..., 2n, 3) [m] for nodes ``x`` (n,) [m], ``w`` [m, down] and
    ``theta`` [rad] of shape (..., n) (one row, or a block of rows)."""
    plus, minus = edge_deflections(w, theta, ell)
    x = np.broadcast_to(x, plus.shape)
    y = np.full(plus.shape, ell)
    return np.concatenate([np.stack([x, y, -plus], axis=-1), np.stack([x, -y, -minus], axis=-1)], axis=-2)


def _hdf_item(h5_name: str, dataset: str, dims: str, number_type: str = "Float", precision: int = 8) -> str:
    return (f'<DataItem Dimensions="{dims}" NumberType="{number_type}" Precision="{precision}" '
            f'Format="HDF">{h5_name}:{dataset}</DataItem>')


def _slab(h5_name: str, dataset: str, start: Sequence, count: Sequence, full: Sequence,
          number_type: str = "Float", shape: Sequence | None = None) -> str:
    """HyperSlab DataItem selecting ``count`` values from ``start`` of a dataset of shape
    ``full``, seen as an array of ``shape`` (default: ``count``)."""
    rank = len(full)
    selection = " ".join(map(str, (*start, *([1] * rank), *count)))
    dims = " ".join(map(str, count if shape is None else shape))
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 {rank}" NumberType="Int" Format="XML">{selection}</DataItem>'
            f'{_hdf_item(h5_name, dataset, " ".join(map(str, full)), number_type)}</DataItem>')


def _row_slab(h5_name: str, dataset: str, row, shape: Sequence[int]) -> str:
    """HyperSlab DataItem selecting row ``row`` of a dataset of shape (rows, *shape), as ``shape``."""
    return _slab(h5_name, dataset, (row,) + (0,) * len(shape), (1, *shape), (_ROWS, *shape), shape=shape)


def _escape(text: str) -> str:
    """``&``, ``<``, ``>`` as XML entities (``xml.sax.saxutils.escape``, whose import pulls in
    ``urllib.request``, ``http.client`` and ``ssl``: 16 ms of every run that writes a file)."""
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


class XdmfIndex:
    """The ``.xdmf`` file beside a result file; :meth:`append` one grid per HDF5 row.

    Parameters
    ----------
    path : path of the ``.xdmf`` file to (re)write.
    h5_name : the HDF5 file's name, relative to the folder of ``path``.
    n_nodes : number of deck nodes n (the ribbon has 2n points, n - 1 quadrilaterals).
    """

    def __init__(self, path: str | Path, h5_name: str, n_nodes: int):
        self.path = Path(path)
        self.h5_name = _escape(h5_name)
        self.n_points = 2 * n_nodes
        self.n_cells = n_nodes - 1
        self._n_rows = 0
        # the grids' text, split where the current row count goes (one join per write)
        self._pieces: list[str] = [""]
        self._text: str | None = None  # one grid's text, made once

    @property
    def n_rows(self) -> int:
        return self._n_rows

    def _grid(self, row: int, t: float) -> str:
        """The grid of HDF5 row ``row`` at ``t`` [s]: :meth:`_template` with the two filled in."""
        if self._text is None:
            self._text = self._template()
        return self._text.replace("\0R6\0", f"{row:06d}").replace("\0R\0", str(row)).replace("\0T\0", repr(float(t)))

    def _template(self) -> str:
        """The text of one grid with marks for its row and time, NUL-delimited (no file name holds a NUL)."""
        # The topology is a HyperSlab (of all cells) on purpose.  With a plain topology
        # DataItem, VTK's XDMF reader (ParaView's "XDMF Reader") tries to cache the mesh by
        # the text of the geometry's DataItem, finds none in a HyperSlab and logs the error
        # "Cannot find DataItem element in geometry xml" at every time step (the data are
        # still right); a HyperSlab topology turns that cache off silently.
        n, h5, row = self.n_points, self.h5_name, "\0R\0"
        attributes = "".join(
            f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
            f'{_row_slab(h5, dataset, row, (n,))}</Attribute>'
            for name, dataset in ATTRIBUTES.items())
        return (f'<Grid Name="deck_\0R6\0" GridType="Uniform"><Time Value="\0T\0"/>'
                f'<Topology TopologyType="Quadrilateral" NumberOfElements="{self.n_cells}" NodesPerElement="4">'
                f'{_slab(h5, CELLS, (0, 0), (self.n_cells, 4), (self.n_cells, 4), "Int")}</Topology>'
                f'<Geometry GeometryType="XYZ">{_row_slab(h5, POINTS, row, (n, 3))}</Geometry>'
                f'{attributes}</Grid>\n')

    def append(self, t: float, *, write: bool = True) -> None:
        """Add the grid of the next HDF5 row, at time ``t`` [s], and rewrite the file."""
        first, *rest = self._grid(self.n_rows, t).split(_ROWS)
        self._pieces[-1] += first
        self._pieces.extend(rest)
        self._n_rows += 1
        if write:
            self.write()

    def extend(self, times: Sequence[float], *, write: bool = True) -> None:
        """Add the grids of the next HDF5 rows, at ``times`` [s], and rewrite the file once
        (if ``write``)."""
        for t in times:
            self.append(float(t), write=False)
        if write:
            self.write()

    def text(self) -> str:
        """The XML document for the rows appended so far."""
        return ('<?xml version="1.0"?>\n'
                '<Xdmf Version="3.0" xmlns:xi="http://www.w3.org/2001/XInclude"><Domain>\n'
                '<Grid Name="deck" GridType="Collection" CollectionType="Temporal">\n'
                f'{str(self.n_rows).join(self._pieces)}</Grid>\n</Domain></Xdmf>\n')

    def write(self) -> None:
        """Replace the file atomically: a reader sees the old or the new index, never half."""
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        tmp.write_text(self.text(), encoding="utf-8")
        os.replace(tmp, self.path)
