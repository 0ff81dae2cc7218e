"""The cores used on purpose: BLAS limited to one thread where a loop makes many small solves.

The fits solve thousands of small systems (a few dozen unknowns each). OpenBLAS's
threads cost more than they save there, and on a machine with another busy process they
thrash (a diagnosis took 3-10x longer); the cores are used by parallel files (batch
workers) instead. threadpoolctl sets the limit for the BLAS that numpy actually loaded.
"""
from __future__ import annotations

import functools


def one_blas_thread(fn):
    """Run ``fn`` with BLAS limited to one thread (restored afterwards)."""
    @functools.wraps(fn)
    def limited(*args, **kwargs):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return limited
