"""The error of a raw file that cannot be read at all (one line: file, line, what was expected)."""

from __future__ import annotations

from pathlib import Path


class TrendFileError(ValueError):
    """A raw file that cannot be read at all."""

    def __init__(self, path: Path | str, line: int | None, message: str) -> None:
        where = f"{path}, line {line}" if line else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path, self.line = str(path), line
