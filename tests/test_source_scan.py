"""source.inspect's one streaming pass: the hash of the bytes, and the physical line numbers of
empty lines (DuckDB skips them; line numbers must not), wherever the read blocks fall."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.trends import source


def _empty_lines_reference(data: bytes) -> list[int]:
    """Lines 2.. that are empty ("" or a lone CR) and end with a newline."""
    lines = data.split(b"\n")
    return [k + 1 for k in range(1, len(lines) - 1) if lines[k] in (b"", b"\r")]


@settings(max_examples=150, deadline=None)
@given(
    body=st.lists(st.sampled_from([b"a,1", b"", b"\r", b" ", b"b,22", b"\r\n"]), max_size=30),
    block=st.sampled_from([1, 2, 3, 5, 8, 64]),
)
def test_empty_lines_are_found_across_block_seams(
    tmp_path_factory: pytest.TempPathFactory, body: list[bytes], block: int
) -> None:
    data = b"Time,x\n" + b"\n".join(body) + (b"\n" if body else b"")
    path = tmp_path_factory.mktemp("scan") / "f.csv"
    path.write_bytes(data)
    old = source.BLOCK
    source.BLOCK = block
    try:
        digest, _, _, empty = source._scan(path)
    finally:
        source.BLOCK = old
    assert digest == hashlib.sha256(data).hexdigest()
    assert empty == _empty_lines_reference(data)


def test_a_file_without_empty_lines_has_none(tmp_path: Path) -> None:
    path = tmp_path / "f.csv"
    path.write_bytes(b"Time,x\n" + b"".join(b"2024-01-01T00:%02d,1\n" % m for m in range(60)))
    assert source.inspect(path, None).empty_lines == []
