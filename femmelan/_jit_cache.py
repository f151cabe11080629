"""Where numba keeps femmelan's compiled kernels.

numba invalidates a cached function only when *its own* source file changes, but the
Newton kernel inlines code from kernels.py and linalg.py: after an update of one of
those (``git pull`` on an editable install) the stale machine code would be loaded,
with wrong results or a crash.  So the cache lives in a directory named after a hash
of all of femmelan's sources: any change compiles afresh.  An explicit
``NUMBA_CACHE_DIR`` set by the user wins.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba


def source_hash(package_dir: Path) -> str:
    """SHA-256 (first 16 hex digits) of every ``.py`` file of the package, in path order."""
    digest = hashlib.sha256()
    for path in sorted(package_dir.rglob("*.py")):
        digest.update(str(path.relative_to(package_dir)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def femmelan_hash() -> str:
    """:func:`source_hash` of femmelan itself, once per process (the cache directory at
    import and every result file's provenance; ~30 ms each)."""
    return source_hash(Path(__file__).parent)


def configure() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "femmelan"
    numba.config.CACHE_DIR = str(base / f"numba-{femmelan_hash()}")
