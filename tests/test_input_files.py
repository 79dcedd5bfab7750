"""Input files that cannot hang, exhaust memory or crash a run (bayesmotion.data.input_files)."""

from __future__ import annotations

import io
import os
import struct
import zipfile

import numpy as np
import pytest

from bayesmotion.data.input_files import (
    load_json,
    load_npz,
    parse_json,
    read_bytes,
    read_text,
    regular_file,
)
from bayesmotion.errors import DataError


def test_only_regular_files_are_read(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(DataError, match="pipe.csv: is a FIFO, not a regular springs file: "
                                        "reading it could block forever"):
        read_text(fifo, "springs file")
    with pytest.raises(DataError, match="is a folder, not a file"):
        regular_file(tmp_path)
    with pytest.raises(DataError, match="missing.json: no such JSON file"):
        load_json(tmp_path / "missing.json")
    with pytest.raises(DataError, match="is a device, not a regular file"):
        read_bytes("/dev/zero")               # a read of it would never end


def test_a_file_beyond_its_readers_limit_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "big.txt"
    path.write_bytes(b"x" * 2048)
    with pytest.raises(DataError, match="big.txt: is 2048 bytes, more than the 1024 bytes a "
                                        "text file may have"):
        read_bytes(path, "text file", max_bytes=1024)
    assert read_bytes(path, max_bytes=2048) == b"x" * 2048
    with pytest.raises(DataError, match=r"big.txt/inner: cannot be read \(Not a directory\)"):
        read_bytes(path / "inner")
    (tmp_path / "latin.txt").write_bytes(b"ok\n\xff\n")
    with pytest.raises(DataError, match=r"latin.txt, line 2: is not utf-8 text"):
        read_text(tmp_path / "latin.txt")


@pytest.mark.parametrize("text, message", [
    ('{"x": NaN}', "line 1: 'NaN' is not a JSON number"),
    ('[1,\n Infinity]', "line 2: 'Infinity' is not a JSON number"),
    ('[1,\n -Infinity]', "line 2: '-Infinity' is not a JSON number"),
    ('{"x":\n\n 1e400}', "line 3: the number 1e400 is beyond the range of floats"),
    ('[-1e309]', "the number -1e309 is beyond the range of floats"),
    ("[" + "9" * 5000 + "]", "an integer of 5000 digits is too large"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply to read"),
    ('{"x": [1, 2}', "line 1: not valid JSON"),
    ("NaN", "line 1: 'NaN' is not a JSON number"),                 # found at position 0
    ("[" + "9" * 31 + "]", "an integer of 31 digits is too large"),
])
def test_json_is_strict_and_names_the_line(text, message):
    with pytest.raises(DataError) as info:
        parse_json(text, "in.json")
    assert message in str(info.value) and str(info.value).startswith("in.json")


def test_ordinary_json_reads_as_python_reads_it():
    text = '{"a": [1, 2.5, -3e-5, 1e308], "b": {"c": null, "d": true}, "e": "NaN"}'
    assert parse_json(text, "x.json") == {"a": [1, 2.5, -3e-5, 1e308],
                                          "b": {"c": None, "d": True}, "e": "NaN"}
    assert parse_json("[" + "9" * 30 + "]", "x.json") == [int("9" * 30)]   # 30 digits: fine


def npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def test_an_npz_is_read_whole_and_checked(tmp_path):
    good = tmp_path / "good.npz"
    good.write_bytes(npz_bytes(observations=np.arange(6.0).reshape(2, 3)))
    np.testing.assert_array_equal(load_npz(good)["observations"],
                                  np.arange(6.0).reshape(2, 3))
    npy = tmp_path / "renamed.npz"
    np.save(open(npy, "wb"), np.ones(3))
    with pytest.raises(DataError, match="is a single .npy array, not an .npz archive"):
        load_npz(npy)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:100])
    with pytest.raises(DataError, match="is not an .npz archive .*truncated"):
        load_npz(cut)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04" + b"\x00" * 40)
    with pytest.raises(DataError, match="junk.npz: "):
        load_npz(junk)
    high = tmp_path / "high.npz"                  # sorts after the .npy magic, is not it
    high.write_bytes(b"\xff" * 64)
    with pytest.raises(DataError, match="high.npz: is not an .npz archive"):
        load_npz(high)


def test_a_damaged_member_of_a_whole_archive_is_one_error(tmp_path):
    """The zip's directory is intact but a member's compressed bytes are not: the read
    fails inside numpy or zlib, and that is a DataError naming the file too."""
    whole = npz_bytes(observations=np.random.default_rng(0).normal(size=(200, 50)))
    damaged = bytearray(whole)
    middle = len(damaged) // 2
    damaged[middle:middle + 64] = bytes(64)
    path = tmp_path / "damaged.npz"
    path.write_bytes(bytes(damaged))
    with pytest.raises(DataError, match=r"damaged.npz: is damaged or truncated \("):
        load_npz(path)


def test_arrays_with_a_version_2_header_and_at_the_size_limit_are_read(tmp_path):
    path = tmp_path / "v2.npz"
    array = np.arange(12.0).reshape(3, 4)
    with zipfile.ZipFile(path, "w") as archive:
        with archive.open("x.npy", "w") as member:
            np.lib.format.write_array(member, array, version=(2, 0))
    np.testing.assert_array_equal(load_npz(path)["x"], array)
    assert load_npz(path, max_bytes=array.nbytes)["x"].shape == (3, 4)
    with pytest.raises(DataError, match="would need"):
        load_npz(path, max_bytes=array.nbytes - 1)


def test_an_npz_holding_python_objects_is_not_unpickled(tmp_path):
    path = tmp_path / "objects.npz"
    np.savez(path, x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(DataError, match="holds Python objects, which are not read"):
        load_npz(path)


def test_a_few_bytes_that_declare_a_huge_array_are_refused_unallocated(tmp_path):
    """A .npy header saying (10^12,) float64 compresses to nothing: refused from the
    header, before numpy would allocate 8 TB."""
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,), }"
    header = header + " " * (63 - len(header) % 64) + "\n"
    member = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode()
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("x.npy", member + b"\x00" * 1000)
    assert path.stat().st_size < 2000
    with pytest.raises(DataError, match=r"bomb.npz: its arrays would need 7450.6 GiB"):
        load_npz(path)
