"""Depth signs chosen over whole sequences: the README's table, from the runs it describes.

    python benchmarks/sequences.py [--data ../shared/data] [--enumeration]

Two runs of the default experiment (15 DeepMimic clips, leave-one-clip-out, orthographic
markers with 5 mm noise), each scored before sequence inference (``independent``: every
segment alone, the paper's) and after (``bone_signs``): the closed form (Eq. 5), and
``experiment=best`` (Gauss-Newton with bone lengths and hinges); then the same closed form
on CMU motion capture (``markers.set=common``): leave-one-file-out on the four BVH files,
and across datasets (trained on DeepMimic, tested on CMU 01_01 and 131_01-03, each test
figure rescaled to the training bone lengths). Printed per row:
depth-aligned MPJPE, MPJPE and PA-MPJPE (mm), the fraction of bone-frames with the true
depth sign, and the run's seconds (one process each, results.json read back).

``--enumeration``: only the sign step's enumeration of every frame's ``2^B`` sign fields
(``depth_signs.frame_minima``, the two halves met in the middle) against its definition, a
loop over frames scoring every field, on the same random problems of 17 bones (the
DeepMimic figure's) and 18 (the most it enumerates): seconds and the ratio.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

METRICS = "metrics=[mpjpe_depth_aligned,mpjpe,pa_mpjpe]"


def runs(data: Path) -> dict[str, list[str]]:
    cmu = f"[{data / 'cmu'}/*.bvh]"
    return {
        "closed form": ["sequences.inference=bone_signs", METRICS],
        "gauss_newton, bone lengths + hinges (experiment=best)": ["experiment=best"],
        "CMU leave-one-file-out, closed form": [
            "source=bvh", f"source.paths={cmu}", "markers.set=common",
            "sequences.inference=bone_signs", METRICS],
        "DeepMimic -> CMU, closed form": [
            "test_source=bvh", f"test_source.paths={cmu}", "markers.set=common",
            "markers.normalize_bones=true", "sequences.inference=bone_signs", METRICS],
    }


def run(args: list[str], folder: Path) -> tuple[dict, float]:
    command = [sys.executable, "-m", "bayesmotion", *args, f"hydra.run.dir={folder}"]
    tick = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    seconds = time.perf_counter() - tick
    return json.loads((folder / "results.json").read_text()), seconds


def every_field_per_frame(linear: np.ndarray, coupling: np.ndarray) -> np.ndarray:
    """The definition: on each frame, every field's energy, the least chosen."""
    from bayesmotion.inference.depth_signs import sign_fields

    n_bones = linear.shape[1]
    fields = sign_fields(np.arange(2 ** n_bones), n_bones)
    out = np.empty_like(linear)
    for t in range(len(linear)):
        energy = fields @ linear[t] + 0.5 * np.sum((fields @ coupling[t]) * fields, axis=1)
        out[t] = fields[int(energy.argmin())]
    return out


def enumeration() -> None:
    from bayesmotion.inference.depth_signs import frame_minima

    rng = np.random.default_rng(0)
    print("| bones | frames | per-frame loop (s) | met in the middle (s) | ratio | same fields |")
    print("| ---: | ---: | ---: | ---: | ---: | --- |")
    for n_bones, n_frames in ((17, 200), (18, 200)):
        linear = rng.normal(size=(n_frames, n_bones))
        coupling = rng.normal(size=(n_frames, n_bones, n_bones))
        coupling = coupling + np.swapaxes(coupling, 1, 2)
        coupling[:, np.arange(n_bones), np.arange(n_bones)] = 0.0
        tick = time.perf_counter()
        expected = every_field_per_frame(linear, coupling)
        loop = time.perf_counter() - tick
        tick = time.perf_counter()
        found = frame_minima(linear, coupling)
        shipped = time.perf_counter() - tick
        print(f"| {n_bones} | {n_frames} | {loop:.2f} | {shipped:.3f} | {loop / shipped:.0f} | "
              f"{np.array_equal(found, expected)} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path,
                        default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
    parser.add_argument("--enumeration", action="store_true")
    arguments = parser.parse_args()
    if arguments.enumeration:
        enumeration()
        return
    data = arguments.data.resolve()
    print("| solve | sequence inference | depth-aligned MPJPE | MPJPE | PA-MPJPE | "
          "true signs | seconds |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as scratch:
        for index, (label, args) in enumerate(runs(data).items()):
            results, seconds = run(args, Path(scratch) / f"run{index}")
            signs = results["sequence_inference"]
            for estimator, inference, agreement in (
                    ("independent", "independent", signs["sign_agreement_before"]),
                    ("bayes", "bone_signs", signs["sign_agreement_after"])):
                scores = results["metrics"][estimator]
                print(f"| {label} | {inference} | {scores['mpjpe_depth_aligned_mm']:.1f} | "
                      f"{scores['mpjpe_mm']:.1f} | {scores['pa_mpjpe_mm']:.1f} | "
                      f"{agreement:.3f} | {seconds:.0f} |")
            print(f"<!-- bayesmotion {' '.join(args)} -->")


if __name__ == "__main__":
    main()
