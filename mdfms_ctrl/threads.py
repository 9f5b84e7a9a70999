"""The process's BLAS and OpenMP thread pools (threadpoolctl), found once."""

from __future__ import annotations

import functools
from typing import Any

from threadpoolctl import ThreadpoolController

__all__ = ["single_threaded_blas", "thread_pools"]


@functools.cache
def thread_pools() -> ThreadpoolController:
    """The process's BLAS/OpenMP thread pools (finding them reads every loaded library's header:
    about 1 ms, paid by every design and every sweep point otherwise)."""
    return ThreadpoolController()


def single_threaded_blas() -> Any:
    """A context in which BLAS and OpenMP run on one thread (the designs' threads, or worker
    processes, that share the machine's cores: threads of their own would only contend)."""
    return thread_pools().limit(limits=1)
