"""The whole-sequence posterior, blended and smoothed: how wide it is and whether it is right.

    python benchmarks/sequence_posterior.py [--data ../shared/data]

For the default experiment (15 DeepMimic clips, leave-one-clip-out, orthographic markers
with 5 mm noise, the closed form) and for leave-one-file-out on the CMU BVH files
(``markers.set=common``), one run each with ``sequences.posterior=smoothed`` (which reports
the blend's own deviations beside the smoothed ones; results.json read back). Printed per
row, pooled over every frame of every test sequence (one depth offset per sequence
removed, as a single view leaves it open): the MPJPE of the posterior's mean, its mean
standard deviation, and the fraction of true coordinates within one and two standard
deviations (0.683 and 0.954 when calibrated), overall and in depth (the camera looks
along y).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from sequences import run  # the sibling benchmark's: one run in its own process

DEPTH_AXIS = 1


def runs(data: Path) -> dict[str, list[str]]:
    return {"DeepMimic leave-one-clip-out": [],
            "CMU leave-one-file-out": [
                "source=bvh", f"source.paths=[{data / 'cmu'}/*.bvh]", "markers.set=common"]}


def pooled(items: list[dict], key: str, weight: str = "coordinates_counted") -> float:
    weights = np.array([item[weight] for item in items], dtype=np.float64)
    values = np.array([item[key] for item in items], dtype=np.float64)
    return float(np.sum(weights * values, axis=0) / weights.sum()) if values.ndim == 1 \
        else np.sum(weights[:, None] * values, axis=0) / weights.sum()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path,
                        default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
    data = parser.parse_args().data.resolve()
    print("| test | posterior | MPJPE of its mean (mm) | mean std (mm) | within 1 sd "
          "(depth) | within 2 sd (depth) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as scratch:
        for index, (label, args) in enumerate(runs(data).items()):
            results, _ = run([*args, "sequences.posterior=smoothed", "outputs.formats=[npz]"],
                             Path(scratch) / str(index))
            sequences = [item for item in results["sequences"].values()
                         if isinstance(item, dict) and item.get("posterior")
                         and item["posterior"]["coordinates_counted"]]
            smoothed = [item["posterior"] for item in sequences]
            blended = [dict(item["posterior"]["blended"],
                            coordinates_counted=item["posterior"]["coordinates_counted"])
                       for item in sequences]
            track = [dict(coordinates_counted=item["posterior"]["coordinates_counted"],
                          error=item["track_mpjpe_sequence_aligned_mm"]) for item in sequences]
            rows = {"blended": (pooled(track, "error"), blended),
                    "smoothed": (pooled(smoothed, "mean_mpjpe_sequence_aligned_mm"), smoothed)}
            for kind, (error, items) in rows.items():
                one = pooled(items, "fraction_within_1sd_by_axis")
                two = pooled(items, "fraction_within_2sd_by_axis")
                print(f"| {label} | {kind} | {error:.1f} | {pooled(items, 'mean_std_mm'):.1f} "
                      f"| {one.mean():.3f} ({one[DEPTH_AXIS]:.3f}) "
                      f"| {two.mean():.3f} ({two[DEPTH_AXIS]:.3f}) |")


if __name__ == "__main__":
    main()
