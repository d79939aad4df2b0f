"""How many torch threads a training run should use: the cores that are free right now.

SAC's updates are small matrix products; with two threads on two cores that another process
also keeps busy, each update waits for the slower thread and training slows 5-10x. So the rule
is: measure, over half a second before training, how busy the machine's cores are (from
`/proc/stat`, everything but this process), and use the cores left free, rounded, at least 1
and at most the number asked for. Where `/proc/stat` cannot be read, the number asked for.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _cpu_ticks() -> tuple[int, int] | None:
    """(busy, total) jiffies of all cores since boot, from /proc/stat's first line."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except (OSError, IndexError):
        return None
    values = [int(v) for v in fields[:8]]
    idle = values[3] + values[4]  # idle + iowait
    return sum(values) - idle, sum(values)


def _own_ticks() -> int:
    t = os.times()
    return int((t.user + t.system) * os.sysconf("SC_CLK_TCK"))


def cores_in_use_by_others(sample_s: float = 0.5) -> float | None:
    """Cores kept busy by other processes over `sample_s` seconds (None: not measurable)."""
    a, own_a = _cpu_ticks(), _own_ticks()
    time.sleep(sample_s)
    b, own_b = _cpu_ticks(), _own_ticks()
    if a is None or b is None or b[1] <= a[1]:
        return None
    cores = os.cpu_count() or 1
    busy = (b[0] - a[0]) - (own_b - own_a)
    return max(0.0, cores * busy / (b[1] - a[1]))


def threads_for(requested: int, sample_s: float = 0.5) -> tuple[int, str]:
    """(threads, why): `requested` (0: every core) cut to the cores free of other work."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    want = min(requested, cores) if requested > 0 else cores
    others = cores_in_use_by_others(sample_s)
    if others is None:
        return want, f"{want} (asked {requested or 'all'}; machine load unknown)"
    free = cores - others
    n = max(1, min(want, int(free + 0.5)))
    return (
        n,
        f"{n} of {cores} cores ({others:.1f} busy with other work; asked {requested or 'all'})",
    )


@contextmanager
def torch_threads(requested: int) -> Iterator[tuple[int, str]]:
    """Run the block on `threads_for(requested)` torch threads, then restore the count;
    yields (threads, why)."""
    import torch

    threads, why = threads_for(requested)
    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield threads, why
    finally:
        torch.set_num_threads(prev)
