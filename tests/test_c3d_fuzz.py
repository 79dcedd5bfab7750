"""Fuzzing the ``c3d`` source with corrupt versions of real-motion C3D files.

Property: for any mutation (truncation, byte flips, deleted or duplicated 512-byte blocks,
deleted byte ranges, inserted junk, extreme header words, parameter values and floats),
``C3dSource.read_file`` either returns positions of the declared shape that are finite or
NaN, or raises a ``DataError`` naming the file; never another exception, a crash, a hang
or an absurd allocation.

ezc3d is C++: unguarded, about one mutation in 80 crashed the interpreter or hung it (see
``plugins/c3d/structure.py``). So the reading runs in a persistent child process: a
segfault or abort there, or no answer within ``HANG_S``, fails the example (and hypothesis
shrinks it) instead of killing pytest. The child runs under a 3 GiB address-space limit and
reports its peak memory (on Linux), so an absurd allocation fails too instead of swapping
the machine.
"""

from __future__ import annotations

import collections
import json
import math
import selectors
import struct
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
ezc3d = pytest.importorskip("ezc3d")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from bayesmotion.outputs.track_export import write_markers  # noqa: E402

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
BLOCK = 512
HANG_S = 10.0                   # no answer for this long: a hang
MAX_RSS_MB = 1024               # the child's peak memory may not pass this
EXAMPLES = 1000

CHILD = r"""
import json, sys, traceback
LINUX = sys.platform.startswith("linux")
if LINUX:
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
from pathlib import Path
import numpy as np
from bayesmotion.errors import DataError
from bayesmotion.plugins.c3d import C3dConfig, C3dSource
reader = C3dSource(C3dConfig(plugin="c3d", cache=False))
for line in sys.stdin:
    path = line.rstrip("\n")
    try:
        motion = reader.read_file(Path(path))
        p = motion.positions
        problems = []
        if not (isinstance(p, np.ndarray) and p.ndim == 3 and p.shape[2] == 3):
            problems.append(f"positions shape {getattr(p, 'shape', None)}")
        elif p.shape[1] != len(motion.names) or p.shape[0] < 1 or p.shape[1] < 1:
            problems.append(f"shape {p.shape} for {len(motion.names)} names")
        elif np.isinf(p).any():
            problems.append("infinite positions")
        if not (np.isfinite(motion.fps) and motion.fps > 0):
            problems.append(f"fps {motion.fps}")
        result = {"outcome": "parsed" if not problems else "bad", "problems": problems,
                  "shape": list(np.shape(p))}
    except DataError as error:
        cause = error.__cause__
        memory = isinstance(cause, MemoryError) or "bad_alloc" in str(error) \
            or "_M_default_append" in str(error)
        named = error.path == path and str(error).startswith(path + ": ")
        result = {"outcome": "DataError" if named and not memory else "bad",
                  "message": str(error)[:300], "memory": memory, "named": named}
    except BaseException as error:
        result = {"outcome": "bad", "message": traceback.format_exc()[-2000:]}
    result["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 if LINUX else 0
    print(json.dumps(result), flush=True)
"""


class Child:
    """The persistent reader process; restarted after a crash or a hang."""

    def __init__(self) -> None:
        self.process: subprocess.Popen | None = None

    def start(self) -> None:
        self.process = subprocess.Popen([sys.executable, "-c", CHILD], cwd=REPO,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=subprocess.DEVNULL, text=True, bufsize=1)

    def stop(self) -> None:
        if self.process is not None:
            self.process.kill()
            self.process.wait()
            self.process = None

    def read(self, path: Path, timeout: float = HANG_S) -> dict:
        if self.process is None or self.process.poll() is not None:
            self.start()
        process = self.process
        try:
            process.stdin.write(f"{path}\n")
            process.stdin.flush()
        except BrokenPipeError:
            pass
        selector = selectors.DefaultSelector()
        selector.register(process.stdout, selectors.EVENT_READ)
        ready = selector.select(timeout)
        selector.close()
        if not ready:
            self.stop()
            return {"outcome": "hang", "message": f"no answer in {timeout} s"}
        line = process.stdout.readline()
        if not line:
            code = process.wait()
            self.process = None
            return {"outcome": "crash", "message": f"reader died with exit code {code}"
                                                   f" (negative: killed by that signal)"}
        return json.loads(line)


def real_motion_files(folder: Path) -> list[Path]:
    """C3D files of real motion: the DeepMimic walk, whole, short, and with analogs."""
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    clip = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(60.0)[0]
    markers = clip.markers.copy()
    markers[10:20, 3] = np.nan
    markers[40, :5] = np.nan
    paths = [write_markers(folder / "walk.c3d", markers, clip.marker_names, clip.fps),
             write_markers(folder / "walk_short.c3d", markers[:8, :4],
                           clip.marker_names[:4], clip.fps)]

    # With analog channels (the pelvis speed, sampled 4 times a frame), written by ezc3d.
    c3d = ezc3d.c3d()
    n_frames = 30
    points = np.ones((4, 6, n_frames))
    points[:3] = np.nan_to_num(markers[:n_frames, :6] * 1000).transpose(2, 1, 0)
    speed = np.linalg.norm(np.gradient(clip.markers[:n_frames, 0], axis=0), axis=1)
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([clip.fps])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(clip.marker_names[:6])
    c3d.add_parameter("POINT", "UNITS", "mm")
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = np.array([clip.fps * 4])
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = ["speed", "speed2"]
    c3d["data"]["points"] = points
    c3d["data"]["analogs"] = np.repeat(np.stack([speed, 2 * speed])[None], 4, axis=2)
    c3d.write(str(folder / "walk_analog.c3d"))
    paths.append(folder / "walk_analog.c3d")
    return paths


def parameter_values(data: bytes) -> list[tuple[int, int, int]]:
    """(type, offset, size) of every parameter's values in a valid file."""
    found = []
    position = (data[0] - 1) * BLOCK + 4
    while True:
        length, group = struct.unpack_from("<bb", data, position)
        if length == 0:
            break
        at = position + 2 + abs(length)
        offset = struct.unpack_from("<H", data, at)[0]
        if group > 0:
            kind, n_dims = struct.unpack_from("<bB", data, at + 2)
            dims = data[at + 4:at + 4 + n_dims]
            size = abs(kind) * (math.prod(dims) if n_dims else 1)
            if size:
                found.append((kind, at + 4 + n_dims, size))
        if offset == 0:
            break
        position = at + offset
    return found


WORDS = [0, 1, 2, 3, 4, 8, 18, 75, 76, 77, 127, 128, 255, 256, 1000, 0x7FFF, 0x8000,
         0xFFFE, 0xFFFF]
FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 0.5, 1e-30, 60.0, -60.0, 1e9,
          1e30, -1e30, 3.4e38]
ANY = st.integers(0, 2 ** 31)

OPERATIONS = st.one_of(
    st.tuples(st.just("truncate"), ANY),
    st.tuples(st.just("flip"), ANY, st.integers(1, 255)),
    st.tuples(st.just("flips"), st.lists(st.tuples(ANY, st.integers(1, 255)), min_size=2,
                                         max_size=8)),
    st.tuples(st.just("set_byte"), ANY, st.sampled_from([0, 1, 0x7F, 0x80, 0xFE, 0xFF])),
    st.tuples(st.just("delete_block"), ANY),
    st.tuples(st.just("duplicate_block"), ANY),
    st.tuples(st.just("delete_range"), ANY, st.integers(1, 600)),
    st.tuples(st.just("duplicate_range"), ANY, st.integers(1, 600)),
    st.tuples(st.just("insert_junk"), ANY, st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("header_word"), st.integers(1, 12),
              st.sampled_from(WORDS) | st.integers(0, 0xFFFF)),
    st.tuples(st.just("structure_word"), ANY, st.sampled_from(WORDS)),
    st.tuples(st.just("float"), ANY, st.sampled_from(FLOATS)),
    st.tuples(st.just("parameter_value"), ANY, ANY, st.sampled_from(WORDS),
              st.sampled_from(FLOATS)),
)


def mutate(data: bytes, operations, values: list[tuple[int, int, int]]) -> bytes:
    out = bytearray(data)
    for op, *args in operations:
        n = len(out)
        if op == "truncate":
            del out[args[0] % (n + 1):]
        elif op in ("flip", "flips") and n:
            for at, mask in ([args] if op == "flip" else args[0]):
                out[at % n] ^= mask
        elif op == "set_byte" and n:
            out[args[0] % n] = args[1]
        elif op == "delete_block" and n >= BLOCK:
            block = args[0] % (n // BLOCK)
            del out[block * BLOCK:(block + 1) * BLOCK]
        elif op == "duplicate_block" and n >= BLOCK:
            block = args[0] % (n // BLOCK)
            out[block * BLOCK:block * BLOCK] = out[block * BLOCK:(block + 1) * BLOCK]
        elif op == "delete_range" and n:
            at = args[0] % n
            del out[at:at + args[1]]
        elif op == "duplicate_range" and n:
            at = args[0] % n
            out[at:at] = out[at:at + args[1]]
        elif op == "insert_junk":
            at = args[0] % (n + 1)
            out[at:at] = args[1]
        elif op == "header_word" and n >= 2 * args[0]:
            struct.pack_into("<H", out, 2 * (args[0] - 1), args[1])
        elif op == "structure_word" and n >= 2:
            at = args[0] % (min(n, 3 * BLOCK) - 1)          # header and parameters
            struct.pack_into("<H", out, at, args[1])
        elif op == "float" and n >= 4:
            at = args[0] % (n - 3)
            struct.pack_into("<f", out, at, args[1])
        elif op == "parameter_value" and values:
            kind, at, size = values[args[0] % len(values)]
            if kind == 4:
                where = at + 4 * (args[1] % (size // 4))
                if where + 4 <= n:
                    struct.pack_into("<f", out, where, args[3])
            elif kind == 2:
                where = at + 2 * (args[1] % (size // 2))
                if where + 2 <= n:
                    struct.pack_into("<H", out, where, args[2])
            elif at + size <= n:
                out[at + args[1] % size] = args[2] & 0xFF
    return bytes(out)


@pytest.fixture(scope="module")
def bases(tmp_path_factory) -> list[tuple[bytes, list]]:
    folder = tmp_path_factory.mktemp("fuzz_bases")
    found = []
    for path in real_motion_files(folder):
        data = path.read_bytes()
        found.append((data, parameter_values(data)))
    return found


@pytest.fixture(scope="module")
def child(bases, tmp_path_factory):
    reader = Child()
    warm = tmp_path_factory.mktemp("fuzz_warm") / "warm.c3d"
    warm.write_bytes(bases[0][0])
    assert reader.read(warm, timeout=120)["outcome"] == "parsed"
    yield reader
    reader.stop()


def test_the_bases_are_read(bases, child, tmp_path):
    for index, (data, values) in enumerate(bases):
        path = tmp_path / f"base{index}.c3d"
        path.write_bytes(data)
        result = child.read(path)
        assert result["outcome"] == "parsed", result
        assert len(values) > 10


def test_corrupt_real_motion_files(bases, child, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "mutated.c3d"
    outcomes: collections.Counter = collections.Counter()

    @settings(max_examples=EXAMPLES, derandomize=True, database=None,
              deadline=timedelta(seconds=5), print_blob=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.filter_too_much])
    @given(base=st.integers(0, len(bases) - 1),
           operations=st.lists(OPERATIONS, min_size=1, max_size=4))
    def check(base, operations):
        data, values = bases[base]
        path.write_bytes(mutate(data, operations, values))
        result = child.read(path)
        outcomes[result["outcome"]] += 1
        assert result["outcome"] in ("parsed", "DataError"), result
        assert result["rss_mb"] < MAX_RSS_MB, result

    check()
    # Both ways out were exercised, many times.
    assert outcomes["parsed"] >= 100 and outcomes["DataError"] >= 300, outcomes
    assert sum(outcomes.values()) >= EXAMPLES
