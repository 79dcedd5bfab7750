"""Fuzzing the BVH reader with damaged copies of real files.

The seeds are the four CMU BVH files cut to their header and first frames (cut here, from
the shared data; no copy is kept). Each example damages one seed by a few random
truncations, byte flips, deleted or duplicated lines and inserted junk. Whatever the bytes,
``read_file`` must either return finite positions of the right shape or raise
:class:`DataError` naming the file, and must never hang.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayesmotion.data.file_source import ParsedMotion
from bayesmotion.errors import DataError
from bayesmotion.plugins.bvh import BvhConfig, BvhSource

from byte_mutations import mutate
from conftest import CMU

pytestmark = pytest.mark.slow

CMU_FILES = ("01_01", "131_01", "131_02", "131_03")
SEED_FRAMES = 20


def seed_bytes(name: str) -> bytes:
    """The header of a CMU file and its first frames, with ``Frames:`` saying so."""
    data = (CMU / f"{name}.bvh").read_bytes()
    lines = data.splitlines(keepends=True)
    first = next(i for i, line in enumerate(lines) if line.startswith(b"Frame Time")) + 1
    header = [b"Frames: %d\r\n" % SEED_FRAMES if line.startswith(b"Frames:") else line
              for line in lines[:first]]
    return b"".join(header + lines[first:first + SEED_FRAMES])


def load_seeds() -> list[bytes]:
    if not all((CMU / f"{name}.bvh").is_file() for name in CMU_FILES):
        return []
    return [seed_bytes(name) for name in CMU_FILES]


SEEDS = load_seeds()
READER = BvhSource(BvhConfig(plugin="bvh", cache=False))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("bvh_fuzz")


@pytest.mark.needs_cmu
@settings(max_examples=1000, deadline=2000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_damaged_files_parse_or_raise_data_error(workdir, data):
    seed = data.draw(st.sampled_from(range(len(SEEDS))), label="seed")
    content = mutate(SEEDS[seed], data.draw)
    path = workdir / f"mutant_{seed}.bvh"
    path.write_bytes(content)
    try:
        parsed = READER.read_file(path)
    except DataError as error:
        assert isinstance(error, ValueError)
        assert str(path) in str(error)
        return
    assert isinstance(parsed, ParsedMotion)
    positions = parsed.positions
    assert positions.ndim == 3 and positions.shape[1:] == (len(parsed.names), 3)
    assert positions.shape[0] >= 1
    assert np.isfinite(positions).all()
    assert all(0 <= a < len(parsed.names) and 0 <= b < len(parsed.names)
               for a, b in parsed.sticks)
    assert parsed.fps > 0 and np.isfinite(parsed.fps)


@pytest.mark.needs_cmu
def test_the_seeds_themselves_parse(tmp_path):
    for k, seed in enumerate(SEEDS):
        path = tmp_path / f"seed_{k}.bvh"
        path.write_bytes(seed)
        parsed = READER.read_file(path)
        assert parsed.positions.shape == (SEED_FRAMES, 38, 3)
