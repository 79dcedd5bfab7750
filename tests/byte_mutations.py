"""Damaging a file's bytes for the readers' fuzz tests: a few random truncations, byte
flips, deleted or duplicated lines and inserted junk, drawn by Hypothesis."""

from __future__ import annotations

from hypothesis import strategies as st


def mutate(data: bytes, draw) -> bytes:
    """``data`` damaged by 1 to 4 random edits."""
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["truncate", "flip", "delete_line", "duplicate_line",
                                     "insert"]))
        if not data:
            break
        if kind == "truncate":
            data = data[:draw(st.integers(0, len(data) - 1))]
        elif kind == "flip":
            buffer = bytearray(data)
            for _ in range(draw(st.integers(1, 8))):
                at = draw(st.integers(0, len(buffer) - 1))
                buffer[at] ^= draw(st.integers(1, 255))
            data = bytes(buffer)
        elif kind in ("delete_line", "duplicate_line"):
            lines = data.splitlines(keepends=True)
            at = draw(st.integers(0, len(lines) - 1))
            keep = [lines[at], lines[at]] if kind == "duplicate_line" else []
            data = b"".join(lines[:at] + keep + lines[at + 1:])
        else:
            at = draw(st.integers(0, len(data)))
            junk = draw(st.binary(min_size=1, max_size=16))
            data = data[:at] + junk + data[at:]
    return data
