"""Loading all of ../shared/data/cmu/ cold (parsing) and warm (from the on-disk cache).

Both loads run in this process on the same files, each into a fresh cache folder (so the
first load of each round parses, the second reads the cache), resampled to 20 fps as an
experiment does:

    python benchmarks/load_cmu_cache.py [--data ../shared/data/cmu] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from bayesmotion.data import parse_cache as cache
from bayesmotion.plugins.asf_amc.source import AsfAmcConfig, AsfAmcSource
from bayesmotion.plugins.bvh.source import BvhConfig, BvhSource

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"


def load_all(data: Path) -> int:
    """Every BVH and AMC file of ``data``; returns the number of frames loaded."""
    clips = BvhSource(BvhConfig(plugin="bvh", paths=[str(data / "*.bvh")])).load(20.0)
    clips += AsfAmcSource(AsfAmcConfig(plugin="asf_amc", paths=[str(data / "*.amc")])).load(20.0)
    return sum(clip.n_frames for clip in clips)


def timed(data: Path) -> tuple[float, int]:
    start = time.perf_counter()
    frames = load_all(data)
    return time.perf_counter() - start, frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    files = sorted(args.data.glob("*.bvh")) + sorted(args.data.glob("*.amc"))
    size = sum(f.stat().st_size for f in files) / 1e6
    cold, warm = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as folder:
            os.environ[cache.ENV_VAR] = folder
            seconds, frames = timed(args.data)
            cold.append(seconds)
            seconds, _ = timed(args.data)
            warm.append(seconds)
    print(f"files: {len(files)} ({size:.1f} MB), {frames} frames at 20 fps")
    print(f"cold (parse):      best {min(cold):.3f} s of {args.repeat}")
    print(f"warm (cache):      best {min(warm):.3f} s of {args.repeat}")
    print(f"speed-up ratio (cold / warm): {min(cold) / min(warm):.1f}x")


if __name__ == "__main__":
    main()
