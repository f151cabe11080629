"""The HDF5 writer's background thread (:class:`BlockThread`): it writes one block of rows
at a time while the run's compiled time loop, which releases the GIL, goes on stepping
(:mod:`femmelan.io.writer`)."""

from __future__ import annotations

import signal
import threading
from typing import Callable

from .series import RowBuffer

__all__ = ["BlockThread"]


#: signals blocked in the writer's thread (Ctrl-C and the termination signals of a run)
_MAIN_THREAD_SIGNALS = {getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP", "SIGALRM")
                        if hasattr(signal, name)}


class BlockThread:
    """One background thread that runs ``write(block)`` for one block at a time.

    :meth:`submit` never waits: it hands a block over only when the thread is idle.  An
    exception of ``write`` is kept and raised in the caller's thread by every later
    :meth:`submit` or :meth:`wait` (no later block is written: the file keeps the rows
    before it, as after a kill).  The thread blocks the signals a run stops on, so that they
    reach the main thread (whose handlers only set flags,
    :func:`~femmelan.runners.base.stop_on_signals`) and no write of the thread is
    interrupted."""

    def __init__(self, write: Callable[[RowBuffer], None], name: str):
        self._write = write
        self._block: RowBuffer | None = None
        self._error: BaseException | None = None
        self._stopping = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, _MAIN_THREAD_SIGNALS)
        while True:
            with self._cond:
                while self._block is None and not self._stopping:
                    self._cond.wait()
                if self._block is None:
                    return
                block = self._block
            try:
                self._write(block)
            except BaseException as err:  # noqa: BLE001 -- raised in the caller's thread
                with self._cond:
                    self._error = err
            with self._cond:
                self._block = None
                self._stopping = self._stopping or self._error is not None
                self._cond.notify_all()

    def _raise(self) -> None:
        if self._error is not None:  # for good: no later block may leave a gap in the rows
            raise self._error

    def submit(self, block: RowBuffer) -> bool:
        """Hand ``block`` to the thread if it is idle (True), else leave it (False)."""
        with self._cond:
            self._raise()
            if self._block is not None or self._stopping:
                return False
            self._block = block
            self._cond.notify_all()
            return True

    def wait(self) -> None:
        """Return when the block in flight (if any) is written; raise its error."""
        with self._cond:
            while self._block is not None:
                self._cond.wait()
            self._raise()

    def stop(self) -> None:
        """End the thread after the block in flight."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._thread.join()
