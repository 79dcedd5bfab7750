"""Fuzzing the ``asf_amc`` reader with damaged copies of real CMU files.

Seeds: CMU's ``01.asf`` and ``01_01.amc`` cut here to its header and first 20 frames (read
from ``../shared/data/cmu``; the damaged copies live in a temporary folder only). Damage:
truncation, byte flips, deleted, duplicated and swapped lines, inserted junk (random bytes or
plausible tokens), replaced tokens. Property: reading either gives finite positions of the
right shape, or raises :class:`DataError` naming the damaged file; never another exception,
never a hang (each read runs under an alarm).
"""

from __future__ import annotations

import signal
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayesmotion.errors import DataError
from bayesmotion.plugins.asf_amc import AsfAmcConfig, AsfAmcSource

from conftest import CMU

DATA = CMU
ASF = DATA / "01.asf"
AMC = DATA / "01_01.amc"
SEED_FRAMES = 20
#: A read of the small seeds takes a few milliseconds; this catches a hang or a blow-up.
HANG_SECONDS = 5

pytestmark = [pytest.mark.slow, pytest.mark.needs_cmu]

FUZZ = settings(max_examples=1000, derandomize=True, database=None, deadline=2000,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture,
                                       HealthCheck.filter_too_much])

#: Tokens that are near misses of real content, to reach deeper than random bytes do.
TOKENS = [b"root", b"lfemur", b"ltibia", b"head", b"lhipjoint", b"lshin", b"1", b"2", b"21",
          b"0", b"-1", b"1e309", b"-1e309", b"nan", b"inf", b"-inf", b"1e300", b"0x10",
          b"1.2.3", b"", b" ", b"\t", b"#", b":DEGREES", b":RADIANS", b":FULLY-SPECIFIED",
          b":root", b":bonedata", b":hierarchy", b":units", b":name", b":version",
          b":documentation", b"begin", b"end", b"name", b"direction", b"length", b"axis",
          b"dof", b"limits", b"(", b")", b"(-1 1)", b"(-inf inf)", b"rx", b"ry", b"rz",
          b"tx", b"l", b"XYZ", b"ZYX", b"XXY", b"order", b"position", b"orientation",
          b"angle", b"rad", b"deg", b"mass", b"id", b"\x00", b"\xff\xfe", b"\r", b"\xef\xbb\xbf"]


def seed_amc() -> bytes:
    kept = []
    for line in AMC.read_bytes().splitlines(keepends=True):
        if line.strip().isdigit() and int(line.strip()) > SEED_FRAMES:
            break
        kept.append(line)
    return b"".join(kept)


@st.composite
def damaged(draw, seed: bytes) -> bytes:
    data = seed
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "delete", "duplicate", "swap",
                                     "junk", "tokens", "replace"]))
        lines = data.splitlines(keepends=True) or [b""]
        at = draw(st.integers(0, len(lines) - 1))
        if kind == "truncate":  # a few bytes (a cut last frame) up to nearly everything
            cut = draw(st.integers(1, max(1, len(data) - 1)))
            data = data[:len(data) - cut] if draw(st.booleans()) else data[:cut]
        elif kind == "flip" and data:
            where = draw(st.integers(0, len(data) - 1))
            data = data[:where] + bytes([data[where] ^ draw(st.integers(1, 255))]) + \
                data[where + 1:]
        elif kind == "delete":
            count = draw(st.integers(1, 5))
            data = b"".join(lines[:at] + lines[at + count:])
        elif kind == "duplicate":
            count = draw(st.integers(1, 4))
            data = b"".join(lines[:at + count] + lines[at:at + count] + lines[at + count:])
        elif kind == "swap":
            other = draw(st.integers(0, len(lines) - 1))
            lines[at], lines[other] = lines[other], lines[at]
            data = b"".join(lines)
        elif kind == "junk":
            junk = draw(st.binary(min_size=1, max_size=40))
            data = b"".join(lines[:at] + [junk + draw(st.sampled_from([b"\n", b"\r\n", b""]))]
                            + lines[at:])
        elif kind == "tokens":
            words = draw(st.lists(st.sampled_from(TOKENS), min_size=1, max_size=6))
            data = b"".join(lines[:at] + [b" ".join(words) + b"\r\n"] + lines[at:])
        elif kind == "replace":
            words = lines[at].split()
            if words:
                k = draw(st.integers(0, len(words) - 1))
                words[k] = draw(st.sampled_from(TOKENS))
                lines[at] = b" ".join(words) + b"\r\n"
                data = b"".join(lines)
    return data


@contextmanager
def no_hang(seconds: int = HANG_SECONDS):
    def alarm(signum, frame):
        raise TimeoutError(f"reading took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def read_checked(amc: Path, skeleton: Path, damaged_file: Path) -> None:
    """The property: finite positions of the right shape, or a DataError naming the file."""
    source = AsfAmcSource(AsfAmcConfig(plugin="asf_amc", cache=False, skeleton=str(skeleton)))
    try:
        with no_hang():
            motion = source.read_file(amc)
    except DataError as error:
        assert error.path == str(damaged_file) and str(damaged_file) in str(error), str(error)
        return
    points = motion.positions
    assert points.ndim == 3 and points.shape[1:] == (len(motion.names), 3)
    assert points.shape[0] >= 1 and np.isfinite(points).all()
    assert all(0 <= a < len(motion.names) and 0 <= b < len(motion.names)
               for a, b in motion.sticks)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("asf_amc_fuzz")


def test_seeds_read(folder):
    (folder / "seed.amc").write_bytes(seed_amc())
    source = AsfAmcSource(AsfAmcConfig(plugin="asf_amc", cache=False, skeleton=str(ASF)))
    assert source.read_file(folder / "seed.amc").positions.shape == (SEED_FRAMES, 31, 3)


@FUZZ
@given(data=damaged(seed_amc() if AMC.is_file() else b""))
def test_damaged_amc(folder, data):
    amc = folder / "damaged.amc"
    amc.write_bytes(data)
    read_checked(amc, ASF, amc)


@FUZZ
@given(data=damaged(ASF.read_bytes() if ASF.is_file() else b""))
def test_damaged_asf(folder, data):
    asf = folder / "damaged.asf"
    asf.write_bytes(data)
    amc = folder / "seed.amc"
    if not amc.is_file():
        amc.write_bytes(seed_amc())
    # A damaged skeleton may also make the (sound) motion unreadable: then the error names
    # the motion, which no longer fits the skeleton.
    source = AsfAmcSource(AsfAmcConfig(plugin="asf_amc", cache=False, skeleton=str(asf)))
    try:
        with no_hang():
            motion = source.read_file(amc)
    except DataError as error:
        assert error.path in (str(asf), str(amc)), str(error)
        assert error.path in str(error)
        return
    points = motion.positions
    assert points.shape == (SEED_FRAMES, len(motion.names), 3)
    assert np.isfinite(points).all()
