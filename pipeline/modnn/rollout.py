"""The PI-ModNN step loop as one compiled C call, forward and backward (csrc/rollout_body.h).

Why: the recurrence is 191 sequential steps of tiny ops (a 16-unit GRU, a 1-16-1 f_A), so
PyTorch spends its time in per-op and autograd overhead, not in arithmetic. The C loop runs the
same maths, term by term, window by window, the GRU's input gates included; its backward is the
adjoint recursion through time, and it also reduces every parameter gradient over (window, step)
itself (register-tiled small matrix products and vector sums in a fixed order, so results are
deterministic), so PyTorch only sees the gradients of drive, mass drive and the parameters. The
backward starts below the last non-zero output gradient (a Jacobian row i runs back from horizon
step i only). The structure (and so the monotonicity proof of model.py) is unchanged: the C step
is the same order-preserving map, and tests/test_modnn_monotone.py runs on this path.

The library is built with the system C compiler on first use and cached by source hash under
$THERMOPILOT_CACHE (default ~/.cache/thermopilot). Without a compiler the model falls back to the
PyTorch loop (same results up to float rounding). THERMOPILOT_ROLLOUT=torch forces that path.
Results are deterministic: one thread, fixed loop order, no dependence on torch's thread count.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from functools import cache
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

CSRC = Path(__file__).with_name("csrc")
_SOURCES = ("rollout.c", "rollout_body.h")
_CFLAGS = ("-O3", "-march=native", "-fPIC", "-shared", "-std=c99", "-fno-math-errno")


def cache_dir() -> Path:
    default = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "thermopilot"
    return Path(os.environ.get("THERMOPILOT_CACHE", default))


def _source_key() -> str:
    h = hashlib.sha256(" ".join(_CFLAGS).encode())
    h.update(platform.machine().encode())
    h.update(_cpu_flags().encode())  # -march=native: a library per kind of CPU
    for name in _SOURCES:
        h.update((CSRC / name).read_bytes())
    return h.hexdigest()[:16]


def _cpu_flags() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor()
    return next((ln for ln in text.splitlines() if ln.startswith(("flags", "Features"))), "")


def _build(target: Path) -> None:
    """Compile to a temporary name, then rename: concurrent workers never see half a library."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise OSError("no C compiler (cc/gcc) on PATH")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        subprocess.run(
            [cc, *_CFLAGS, "-I", str(CSRC), str(CSRC / "rollout.c"), "-o", tmp, "-lm"],
            check=True,
            capture_output=True,
            text=True,
        )
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)


def _keep_large_blocks_in_heap() -> None:
    """Each batch allocates and frees ~40 MB of saved states. glibc serves blocks that large by
    mmap, so every batch paid ~5000 page faults (a quarter of an epoch's time); a higher mmap
    threshold reuses the heap instead. glibc only; elsewhere nothing changes."""
    try:
        libc = ctypes.CDLL(None)
        libc.mallopt(-3, 1 << 28)  # M_MMAP_THRESHOLD: 256 MiB
        libc.mallopt(-1, 1 << 29)  # M_TRIM_THRESHOLD: keep freed memory for the next batch
    except (OSError, AttributeError):
        pass


@cache
def library() -> ctypes.CDLL | None:
    """The compiled rollout, or None (PyTorch loop) when it cannot be built or is disabled."""
    if os.environ.get("THERMOPILOT_ROLLOUT", "c") == "torch":
        return None
    try:
        target = cache_dir() / f"rollout-{_source_key()}.so"
        if not target.is_file():
            _build(target)
        lib = ctypes.CDLL(str(target))
        _keep_large_blocks_in_heap()
        return lib
    except (OSError, subprocess.CalledProcessError) as e:
        detail = getattr(e, "stderr", "") or str(e)
        warnings.warn(
            f"compiled rollout unavailable, using the PyTorch loop: {detail}", stacklevel=2
        )
        return None


def available() -> bool:
    return library() is not None


def _ptr(t: Tensor | None) -> ctypes.c_void_p:
    return ctypes.c_void_p(None if t is None else t.data_ptr())


def _fn(name: str, dtype: torch.dtype) -> Any:
    lib = library()
    assert lib is not None
    return getattr(lib, f"{name}_{'f64' if dtype == torch.float64 else 'f32'}")


def _i(*v: int) -> list[ctypes.c_int]:
    return [ctypes.c_int(int(x)) for x in v]


def _d(*v: Tensor | float) -> list[ctypes.c_double]:
    return [ctypes.c_double(float(x)) for x in v]


def _time_major(v: Tensor) -> Tensor:
    """(N, T, ...) -> (T, ..., N), contiguous: the C loops run over windows innermost."""
    return v.permute(1, *range(2, v.dim()), 0).contiguous()


def _window_major(v: Tensor) -> Tensor:
    """(T, ..., N) -> (N, T, ...), the inverse of _time_major."""
    return v.permute(v.dim() - 1, *range(v.dim() - 1))


class _Rollout(torch.autograd.Function):
    """preds = rollout(drive, md, w, wih, bih, wx, whh, bhh, hw, hb, w1, w2, b1, b2, k, c, bm, dm),
    step inputs time-major: drive, md (T, N), w (T, F, N); preds (D, N). The GRU's input gates
    are computed inside the C loop; the backward returns every parameter's gradient from it."""

    @staticmethod
    def forward(ctx: Any, meta: dict[str, Any], *tensors: Tensor) -> Tensor:
        drive, md, w, wih, bih, wx, whh, bhh, hw, hb, w1, w2, b1, b2, k, c, bm, dm = tensors
        xm, keep, e_len = meta["xm"], meta["keep"], meta["e_len"]
        t, n = drive.shape
        h, hf, f = whh.shape[1], w1.shape[0], wih.shape[1]
        save = any(ctx.needs_input_grad[1:])
        new = drive.new_empty
        preds = new(t - e_len + 1, n)
        shapes = [(t, n), (t, n), (t, n), (t, hf, n), (t, h, n), (t, 3 * h, n), (t, h, n)]
        s = [new(sh) if save else None for sh in shapes]
        _fn("rollout_fwd", drive.dtype)(
            *_i(n, t, e_len, h, hf, f, wx is not None, save),
            *map(_ptr, (drive, md, xm, keep, w, wih, bih, wx, whh, bhh, hw)),
            *_d(hb),
            *map(_ptr, (w1, w2, b1)),
            *_d(b2, k, c, bm, dm),
            _ptr(preds),
            *map(_ptr, s),
        )
        if save:
            ctx.meta = meta
            ctx.save_for_backward(*tensors, *s)  # type: ignore[arg-type]
        return preds

    @staticmethod
    def backward(ctx: Any, d_preds: Tensor) -> tuple[Tensor | None, ...]:
        saved = ctx.saved_tensors
        drive, md, w, wih, bih, wx, whh, bhh, hw, hb, w1, w2, b1, b2, k, c, bm, dm = saved[:18]
        s_x, s_m, s_q, s_a, s_h, s_g, s_ghn = saved[18:]
        t, n = drive.shape
        h, hf, f = whh.shape[1], w1.shape[0], wih.shape[1]
        g = 3 * h
        new = drive.new_empty
        d_q, d_md = new(t, n), new(t, n)
        d_w = new(t, f, n) if ctx.needs_input_grad[3] else None
        sizes = [1, 1, 1, 1, 1, 1, h, hf, hf, hf, g * f, g, g, g * h, g]
        grads = torch.zeros(sum(sizes), dtype=torch.float64)
        d_preds = d_preds.contiguous()  # held here: the C call reads it by address
        _fn("rollout_bwd", drive.dtype)(
            *_i(n, t, ctx.meta["e_len"], h, hf, f, wx is not None),
            *map(_ptr, (ctx.meta["keep"], w, wih, wx, whh, hw, w1, w2)),
            *_d(k, c, bm, dm),
            *map(_ptr, (s_x, s_m, s_q, s_a, s_h, s_g, s_ghn, d_preds)),
            *map(_ptr, (d_q, d_md, d_w)),
            _ptr(grads),
        )
        parts = [v.to(drive.dtype) for v in grads.split(sizes)]
        gk, gc, gbm, gdm, ghb, gb2, ghw, gw1, gw2, gb1, gwih, gbih, gwx, gwhh, gbhh = parts
        scalar = [v.reshape(()) for v in (ghb, gb2, gk, gc, gbm, gdm)]
        return (
            None,
            d_q,
            d_md,
            d_w,
            gwih.view(g, f),
            gbih,
            None if wx is None else gwx,
            gwhh.view(g, h),
            gbhh,
            ghw,
            scalar[0],
            gw1,
            gw2,
            gb1,
            scalar[1],
            *scalar[2:],
        )


def rollout(
    drive: Tensor,
    md: Tensor,
    xm: Tensor,
    keep: Tensor | None,
    e_len: int,
    gru: tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor, Tensor],
    head: tuple[Tensor, Tensor],
    f_a: tuple[Tensor, Tensor, Tensor, Tensor],
    gains: tuple[Tensor, Tensor, Tensor, Tensor],
) -> Tensor:
    """Horizon predictions (N, T - e_len + 1) of the step loop.

    drive (N, T): f_B(u) + k T_out (everything in q that is not the state or the GRU head);
    md (N, T): d T_out; xm (N, T): measured x; keep (N, e_len) bool: encoder steps that see the
    measured x (None: all); gru = (w, W_ih, b_ih, wx, W_hh, b_hh) with w (N, T, F) the
    disturbances the GRU sees, W_ih (3H, F) their input weights and wx (3H,) the x column of the
    input weights (None when x does not enter the GRU); head = (weight (H,), bias);
    f_a = (w1, w2, b1, b2) prepared weights; gains = (k, c, b, d).
    """
    w, w_ih, b_ih, wx, whh, bhh = gru
    if w_ih.shape[1] + 2 > 24:  # the C reductions hold at most 24 rows (csrc: MAXK)
        raise ValueError(f"at most 22 GRU inputs in the compiled loop, got {w_ih.shape[1]}")
    dtype = drive.dtype
    tensors = [_time_major(drive), _time_major(md), _time_major(w), w_ih, b_ih, wx, whh, bhh]
    tensors += [*head, *f_a, *gains]
    prepared = [None if v is None else v.to(dtype).contiguous() for v in tensors]
    meta = {
        "xm": _time_major(xm.to(dtype)),
        "keep": None if keep is None else _time_major(keep.to(torch.uint8)),
        "e_len": e_len,
    }
    return _Rollout.apply(meta, *prepared).t()
