"""Resampling, trimming, the parsed-file cache, and the file-source base class."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from bayesmotion.data import parse_cache as cache
from bayesmotion.data.file_source import FileSource, FileSourceConfig, ParsedMotion
from bayesmotion.data.resample import resample_positions, sample_times, trim
from bayesmotion.errors import ConfigError, DataError


def test_integer_decimation_copies_frames_exactly():
    positions = np.random.default_rng(0).normal(size=(121, 2, 3))
    out = resample_positions(positions, 120.0, 20.0)
    assert out.shape == (21, 2, 3)
    np.testing.assert_array_equal(out, positions[::6])


def test_linear_interpolation_between_frames():
    positions = np.arange(5, dtype=float)[:, None, None] * np.ones((1, 1, 3))
    out = resample_positions(positions, 2.0, 3.0)       # times 0, 1/3, 2/3, ... 2 s
    np.testing.assert_allclose(out[:, 0, 0], np.arange(7) * 2.0 / 3.0)


def test_gaps_are_never_filled():
    positions = np.zeros((13, 1, 3))
    positions[5] = np.nan
    out = resample_positions(positions, 12.0, 5.0)       # samples at 0, 2.4, 4.8, 7.2 ...
    missing = np.isnan(out[:, 0, 0])
    # Output times 2.4 and 4.8 (input frames 2.4 and 4.8) touch frame 5 only at 4.8.
    assert missing.tolist() == [t > 4 and t < 6 for t in sample_times(13, 12, 5) * 12]


def test_trim_in_seconds():
    positions = np.arange(10)[:, None, None] * np.ones((1, 1, 3))
    np.testing.assert_array_equal(trim(positions, 10.0, 0.2, 0.5)[:, 0, 0], [2, 3, 4, 5])
    assert trim(positions, 10.0, 2.0).shape[0] == 0


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.ENV_VAR, str(tmp_path / "cache"))
    return tmp_path / "cache"


@dataclass
class TextConfig(FileSourceConfig):
    pass


class TextSource(FileSource):
    """A toy format for the tests: one frame per line, x y z per marker, 10 fps."""

    name: ClassVar[str] = "toy_text"
    Config: ClassVar[type] = TextConfig
    file_extensions: ClassVar[tuple[str, ...]] = (".toy",)
    parses = 0

    def read_file(self, path: Path) -> ParsedMotion:
        type(self).parses += 1
        try:
            rows = np.loadtxt(path, ndmin=2)
        except ValueError as exc:
            raise DataError(path, str(exc)) from None
        scale = self.config.scale or 1.0
        return ParsedMotion(rows.reshape(len(rows), -1, 3) * scale,
                            tuple(f"m{i}" for i in range(rows.shape[1] // 3)), 10.0)


def write_toy(path: Path, frames: int = 30, value: float = 1.0) -> Path:
    rows = np.arange(frames)[:, None] * value * np.ones((1, 6))
    np.savetxt(path, rows)
    return path


def test_file_source_reads_files_folders_and_globs(tmp_path, cache_dir):
    folder = tmp_path / "data"
    folder.mkdir()
    write_toy(folder / "a.toy")
    write_toy(folder / "b.toy")
    (folder / "notes.txt").write_text("not a toy file")
    for paths in ([str(folder)], [str(folder / "*.toy")], [str(folder / "a.toy"),
                                                           str(folder / "b.toy")]):
        source = TextSource(TextConfig(plugin="toy_text", paths=paths))
        clips = source.load(5.0)
        assert [c.name for c in clips] == ["a", "b"]
        assert clips[0].n_frames == 15 and clips[0].fps == 5.0
    with pytest.raises(ConfigError, match="source.paths.*names no .toy file"):
        TextSource(TextConfig(plugin="toy_text", paths=[str(tmp_path / "none*.toy")])).files()
    with pytest.raises(ConfigError, match="source.paths"):
        TextSource(TextConfig(plugin="toy_text")).files()


def test_the_cache_skips_parsing_and_misses_on_changes(tmp_path, cache_dir):
    path = write_toy(tmp_path / "a.toy")
    source = TextSource(TextConfig(plugin="toy_text", paths=[str(path)]))
    TextSource.parses = 0
    first = source.load(10.0)[0]
    second = source.load(10.0)[0]
    assert TextSource.parses == 1
    np.testing.assert_array_equal(first.markers, second.markers)
    scaled = TextSource(TextConfig(plugin="toy_text", paths=[str(path)], scale=2.0))
    np.testing.assert_array_equal(scaled.load(10.0)[0].markers, 2 * first.markers)
    assert TextSource.parses == 2                       # another option, another entry
    write_toy(path, value=3.0)                           # new content, new entry
    np.testing.assert_array_equal(source.load(10.0)[0].markers, 3 * first.markers)
    assert TextSource.parses == 3
    uncached = TextSource(TextConfig(plugin="toy_text", paths=[str(path)], cache=False))
    uncached.load(10.0)
    assert TextSource.parses == 4


def test_a_damaged_cache_entry_is_parsed_again(tmp_path, cache_dir):
    path = write_toy(tmp_path / "a.toy")
    source = TextSource(TextConfig(plugin="toy_text", paths=[str(path)]))
    expected = source.load(10.0)[0].markers
    (entry,) = list(cache_dir.rglob("*.npz"))
    entry.write_bytes(b"not an npz file")
    TextSource.parses = 0
    np.testing.assert_array_equal(source.load(10.0)[0].markers, expected)
    assert TextSource.parses == 1


def test_a_bad_file_is_a_data_error_and_nothing_is_cached(tmp_path, cache_dir):
    path = tmp_path / "bad.toy"
    path.write_text("1 2 3 4 5 6\n1 2 x 4 5 6\n")
    source = TextSource(TextConfig(plugin="toy_text", paths=[str(path)]))
    with pytest.raises(DataError, match="bad.toy"):
        source.load(10.0)
    assert not list(cache_dir.rglob("*.npz")) if cache_dir.exists() else True


def test_same_stem_in_two_folders_is_refused(tmp_path, cache_dir):
    for folder in ("one", "two"):
        (tmp_path / folder).mkdir()
        write_toy(tmp_path / folder / "walk.toy")
    source = TextSource(TextConfig(plugin="toy_text", paths=[str(tmp_path / "*" / "*.toy")]))
    with pytest.raises(ConfigError, match="both called 'walk'"):
        source.load(10.0)


def test_a_killed_writes_temporary_file_is_not_kept_by_the_cache(tmp_path, cache_dir):
    """A write killed between creating its temporary file and the rename leaves
    ``.NAME.XXXX.tmp`` behind; the next entry written in that folder removes it once it
    is older than any write can take (an hour), and leaves a younger one alone."""
    path = write_toy(tmp_path / "a.toy")
    source = TextSource(TextConfig(plugin="toy_text", paths=[str(path)]))
    source.load(10.0)
    (folder,) = {p.parent for p in cache_dir.rglob("*.npz")}
    stale, fresh = folder / ".old.npz.1234.tmp", folder / ".new.npz.5678.tmp"
    stale.write_bytes(b"partial")
    fresh.write_bytes(b"partial")
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    other = write_toy(tmp_path / "b.toy", value=2.0)
    TextSource(TextConfig(plugin="toy_text", paths=[str(other)])).load(10.0)
    assert not stale.exists() and fresh.exists()
