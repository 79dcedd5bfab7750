"""Depth signs chosen over whole sequences: the README's table, from the runs it describes.

    python benchmarks/sequences.py

Two runs of the default experiment (15 DeepMimic clips, leave-one-clip-out, orthographic
markers with 5 mm noise), each scored before sequence inference (``independent``: every
segment alone, the paper's) and after (``bone_signs``): the closed form (Eq. 5), and
``experiment=best`` (Gauss-Newton with bone lengths and hinges). Printed per row:
depth-aligned MPJPE, MPJPE and PA-MPJPE (mm), the fraction of bone-frames with the true
depth sign, and the run's seconds (one process each, results.json read back).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RUNS = {
    "closed form": ["sequences.inference=bone_signs",
                    "metrics=[mpjpe_depth_aligned,mpjpe,pa_mpjpe]"],
    "gauss_newton, bone lengths + hinges (experiment=best)": ["experiment=best"],
}


def run(args: list[str], folder: Path) -> tuple[dict, float]:
    command = [sys.executable, "-m", "bayesmotion", *args, f"hydra.run.dir={folder}"]
    tick = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    seconds = time.perf_counter() - tick
    return json.loads((folder / "results.json").read_text()), seconds


def main() -> None:
    print("| solve | sequence inference | depth-aligned MPJPE | MPJPE | PA-MPJPE | "
          "true signs | seconds |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as scratch:
        for index, (label, args) in enumerate(RUNS.items()):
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
