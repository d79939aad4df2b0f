"""Matplotlib figures as PNG files or as markdown images for Dagster metadata.

Dagster has no plot metadata type: a PNG embedded as a data URI in markdown renders in the UI.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path
from typing import Any


def pyplot() -> Any:
    """matplotlib.pyplot on the headless Agg backend, imported on first use (it costs ~0.3 s,
    which the Dagster code server should not pay at load time)."""
    import matplotlib

    matplotlib.use("Agg")  # no display on servers or in CI
    import matplotlib.pyplot as plt

    return plt


def figure(width: float = 10.0, height: float = 3.5, rows: int = 1) -> tuple[Any, Any]:
    return pyplot().subplots(rows, 1, figsize=(width, height * rows), squeeze=False, sharex=True)


def png_bytes(fig: Any, dpi: int = 90) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=dpi)
    pyplot().close(fig)
    return buf.getvalue()


def data_uri(png: bytes) -> str:
    return f"data:image/png;base64,{base64.b64encode(png).decode()}"


def markdown_image(png: bytes, alt: str) -> str:
    return f"![{alt}]({data_uri(png)})"


def save_png(png: bytes, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
    return path
