"""Worker processes die with their parent: after a kill -9 of `fit --seeds` or a study, no
orphan keeps training at ~500 MB (Linux's PR_SET_PDEATHSIG; elsewhere, a no-op)."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """A ProcessPoolExecutor initializer: SIGKILL this worker when its parent dies (and at once
    if the parent is already gone, which the signal would not catch)."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the call
        os._exit(1)
