"""Provenance of a result file: the software versions, a hash of femmelan's sources, and
the JSON encoder of the ``case`` and ``summary`` attributes."""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import platform
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .._version import __version__

__all__ = ["to_json", "versions", "now"]


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def to_json(data: Any) -> str:
    """JSON text of ``data``; numpy scalars and arrays become numbers and lists."""
    return json.dumps(data, default=_json_default, sort_keys=True)


def now() -> str:
    """The current time, ISO 8601 in UTC to the second (attributes ``created``, ``finished``)."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _version(distribution: str, module: str) -> str:
    """The version of an imported ``module`` (its ``__version__``), else of the installed
    ``distribution`` (package metadata: ~8 ms each, a tenth of a short run's output cost)."""
    found = getattr(sys.modules.get(module), "__version__", None)
    if isinstance(found, str):
        return found
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _source_hash() -> str:
    from .. import _jit_cache

    return _jit_cache.femmelan_hash()


def versions() -> dict[str, str]:
    """Versions of the software that wrote the file (root attributes ``<name>_version``),
    and ``femmelan_source_hash``: a hash of every femmelan source file (an edited
    checkout with the same version number has another hash)."""
    names = {"numpy": ("numpy", "numpy"), "scipy": ("scipy", "scipy"), "scikit_fem": ("scikit-fem", "skfem"),
             "h5py": ("h5py", "h5py"), "numba": ("numba", "numba")}
    found = {f"{key}_version": _version(*names[key]) for key in names}
    found["hdf5_version"] = h5py.version.hdf5_version
    found["python_version"] = platform.python_version()
    found["femmelan_version"] = __version__
    found["femmelan_source_hash"] = _source_hash()
    return found
