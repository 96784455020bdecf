"""Where a computation's threads come from: the cores this process may run on, and BLAS held
to the calling thread while tasks run (the Monte Carlo's chunks, the as-measured runs); and
Python's cyclic garbage collector paused while a large graph of objects is built (a
workbook's cells, WeasyPrint's boxes)."""
from __future__ import annotations

import gc
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # without it BLAS may run its own threads (slower, same numbers)
    threadpool_limits = None

_blas_lock = threading.Lock()
_blas_users = 0
_blas_limit = None


@contextmanager
def single_threaded_blas():
    """BLAS on the calling thread alone while any task of this process runs.

    The products here are small (a few outputs by a few dozen rows by one block): with
    its own threads, numpy's OpenBLAS spends more on waking them than on the product (a
    4 x 14 by 14 x 4096 product takes 18 us of wall time instead of 6 us here), and they
    compete with the worker threads for the cores. The limit (threadpoolctl) is process
    wide: it is set when the first task starts and restored when the last one ends, so
    that concurrent tasks cannot restore it under each other; other threads of the
    process that use BLAS meanwhile run single-threaded too.
    """
    global _blas_users, _blas_limit
    with _blas_lock:
        if _blas_users == 0 and threadpool_limits is not None:
            _blas_limit = threadpool_limits(limits=1, user_api="blas")
        _blas_users += 1
    try:
        yield
    finally:
        with _blas_lock:
            _blas_users -= 1
            if _blas_users == 0 and _blas_limit is not None:
                _blas_limit.restore_original_limits()
                _blas_limit = None


def default_workers() -> int:
    """The cores this process may run on (os.cpu_count() where affinity is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@contextmanager
def collector_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector while a workbook is loaded, built and saved
    (and while WeasyPrint lays out and writes the report's PDF, tolalloc.htmlreport.render).

    openpyxl keeps an object per cell, and every full collection visits all of them: writing
    20,000 rows spent 7 s of 35 s in 14 full collections. WeasyPrint likewise keeps an object
    per box and computed style: the collections during the RV sample's PDF took 0.15-0.2 s of
    its 1.1 s of layout. Reference counting still frees everything that is not in a cycle;
    the cycles (a workbook and its cells) are collected once the collector runs again. The
    collector's earlier state is restored.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
