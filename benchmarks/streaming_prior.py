"""The PCA prior fitted from a stream of segments, against the batch fit.

    python benchmarks/streaming_prior.py [--segments N] [--chunk C] [--batch-segments M]
                                         [--k K] [--repeat R] [--no-tracemalloc]

Real-looking segments of the default experiment's dimension (D = 10 frames x 18 markers x
3 = 540): segments of the embedded DeepMimic clips, each turned by a random angle about the
vertical, moved by a random floor offset (up to 2 m) and given 2 mm of marker noise, made
chunk by chunk. N of them (default 10^6) are streamed into ``PcaGaussianPrior.partial_fit``
C at a time (never held together); M of them (default 10^5, a size whose stack fits) are
fitted by the batch ``fit`` (the SVD), and then streamed too, to check that the two
priors agree. Each runs in its own process so that its peak memory is its own. Prints
seconds, segments per second, the process's peak resident memory (``ru_maxrss``), and the
peak of numpy's allocations (tracemalloc), side by side.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

ANGLES = [0.0, 90.0]
NOISE_M = 0.002
SPREAD_M = 2.0


def real_segments() -> tuple[np.ndarray, int, int]:
    """The embedded clips cut as the default experiment cuts them: (232, 540)."""
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    cut = cut_segments(augment_by_rotation(clips, ANGLES), 10, 5)
    return cut.segments, cut.layout.n_frames, cut.layout.n_markers


def make_chunk(base: np.ndarray, n_frames: int, n_markers: int, n: int,
               rng: np.random.Generator) -> np.ndarray:
    """n segments: real ones, turned about the vertical, moved on the floor, noised."""
    frames = base[rng.integers(len(base), size=n)].reshape(n, n_frames * n_markers, 3)
    angle = rng.uniform(0, 2 * np.pi, size=n)
    c, s = np.cos(angle), np.sin(angle)
    turned = np.empty_like(frames)
    turned[..., 0] = c[:, None] * frames[..., 0] - s[:, None] * frames[..., 1]
    turned[..., 1] = s[:, None] * frames[..., 0] + c[:, None] * frames[..., 1]
    turned[..., 2] = frames[..., 2]
    turned[..., :2] += rng.uniform(-SPREAD_M, SPREAD_M, size=(n, 1, 2))
    turned += rng.normal(scale=NOISE_M, size=turned.shape)
    return turned.reshape(n, -1)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024   # Linux: KiB


def prior(k: int) -> PcaGaussianPrior:
    return PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=k))


def start_measuring(args) -> tuple[np.ndarray, int, int, np.random.Generator, float]:
    """The real segments to draw from, the generator, and the peak RSS before the work
    (tracemalloc started when asked): what both modes begin with."""
    base, n_frames, n_markers = real_segments()
    rng = np.random.default_rng(args.seed)
    before = peak_rss_mb()
    if args.tracemalloc:
        tracemalloc.start()
    return base, n_frames, n_markers, rng, before


def stream(args) -> dict:
    base, n_frames, n_markers, rng, before = start_measuring(args)
    p = prior(args.k)
    making = fitting = 0.0
    started = time.perf_counter()
    for first in range(0, args.segments, args.chunk):
        tick = time.perf_counter()
        chunk = make_chunk(base, n_frames, n_markers, min(args.chunk, args.segments - first),
                           rng)
        making += time.perf_counter() - tick
        tick = time.perf_counter()
        p.partial_fit(chunk)
        fitting += time.perf_counter() - tick
        del chunk
    total = time.perf_counter() - started
    traced = tracemalloc.get_traced_memory()[1] / 2**20 if args.tracemalloc else None
    tracemalloc.stop()
    tick = time.perf_counter()
    p.accumulator_.principal_axes()
    refit = time.perf_counter() - tick
    calls = -(-args.segments // args.chunk)
    return {"mode": "stream", "segments": args.segments, "chunk": args.chunk,
            "dim": int(base.shape[1]), "total_s": total, "make_s": making, "fit_s": fitting,
            "refit_once_s": refit, "calls": calls, "rss_before_mb": before,
            "peak_rss_mb": peak_rss_mb(), "tracemalloc_peak_mb": traced,
            "k": p.n_components, "explained": float(p.explained_variance_ratio_[:args.k].sum())}


def batch(args) -> dict:
    base, n_frames, n_markers, rng, before = start_measuring(args)
    tick = time.perf_counter()
    stacked = np.empty((args.batch_segments, base.shape[1]))
    for first in range(0, args.batch_segments, args.chunk):
        last = min(first + args.chunk, args.batch_segments)
        stacked[first:last] = make_chunk(base, n_frames, n_markers, last - first, rng)
    making = time.perf_counter() - tick
    tick = time.perf_counter()
    fitted = prior(args.k).fit(stacked)
    fitting = time.perf_counter() - tick
    traced = tracemalloc.get_traced_memory()[1] / 2**20 if args.tracemalloc else None
    tracemalloc.stop()
    peak = peak_rss_mb()
    # The same segments streamed: the two priors agree (the stream's memory is not counted).
    tick = time.perf_counter()
    streamed = prior(args.k)
    for first in range(0, args.batch_segments, args.chunk):
        streamed.partial_fit(stacked[first:first + args.chunk])
    streaming = time.perf_counter() - tick
    signs = np.sign(np.sum(streamed.basis_ * fitted.basis_, axis=0))
    return {"mode": "batch", "segments": args.batch_segments, "dim": int(base.shape[1]),
            "make_s": making, "fit_s": fitting, "rss_before_mb": before, "peak_rss_mb": peak,
            "tracemalloc_peak_mb": traced, "stream_same_s": streaming,
            "variances_rel_diff": float(np.max(np.abs(streamed.variances_ / fitted.variances_
                                                      - 1))),
            "basis_max_diff": float(np.max(np.abs(streamed.basis_ * signs - fitted.basis_))),
            "mean_max_diff": float(np.max(np.abs(streamed.mean_ - fitted.mean_)))}


def child(mode: str, argv: list[str]) -> dict:
    done = subprocess.run([sys.executable, __file__, "--mode", mode, *argv],
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def mb(value) -> str:
    return "-" if value is None else f"{value:,.0f} MB"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, default=1_000_000)
    parser.add_argument("--chunk", type=int, default=20_000)
    parser.add_argument("--batch-segments", type=int, default=100_000)
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1,
                        help="run each side this many times (in fresh processes), keep the "
                             "fastest: for a machine that others share")
    parser.add_argument("--no-tracemalloc", dest="tracemalloc", action="store_false")
    parser.add_argument("--mode", choices=["stream", "batch"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mode:
        print(json.dumps(stream(args) if args.mode == "stream" else batch(args)))
        return
    argv = sys.argv[1:]
    # Best of --repeat (another process on the machine only ever slows a run down).
    runs = [child("stream", argv) for _ in range(args.repeat)]
    s = min(runs, key=lambda r: r["total_s"])
    b = min((child("batch", argv) for _ in range(args.repeat)), key=lambda r: r["fit_s"])
    print(f"segments of dimension D = {s['dim']}, K = {args.k}, chunks of {args.chunk:,}"
          f"{f', fastest of {args.repeat} runs' if args.repeat > 1 else ''}")
    print(f"stream: {s['segments']:,} segments in {s['total_s']:.1f} s "
          f"({s['segments'] / s['total_s']:,.0f} segments/s; making the data "
          f"{s['make_s']:.1f} s, partial_fit {s['fit_s']:.1f} s = "
          f"{s['segments'] / s['fit_s']:,.0f} segments/s, of which {s['calls']} refits "
          f"~{s['calls'] * s['refit_once_s']:.1f} s)")
    print(f"        peak RSS {mb(s['peak_rss_mb'])} (before streaming {mb(s['rss_before_mb'])}),"
          f" tracemalloc peak {mb(s['tracemalloc_peak_mb'])}; explained variance "
          f"{s['explained']:.4f}")
    stacked_mb = b["segments"] * b["dim"] * 8 / 2**20
    print(f"batch:  {b['segments']:,} segments stacked ({stacked_mb:,.0f} MB), fit (SVD) "
          f"{b['fit_s']:.1f} s ({b['segments'] / b['fit_s']:,.0f} segments/s)")
    print(f"        peak RSS {mb(b['peak_rss_mb'])} (before {mb(b['rss_before_mb'])}), "
          f"tracemalloc peak {mb(b['tracemalloc_peak_mb'])}")
    print(f"        the same {b['segments']:,} streamed: {b['stream_same_s']:.1f} s; stream vs "
          f"batch: variances {b['variances_rel_diff']:.1e} (relative), basis "
          f"{b['basis_max_diff']:.1e}, mean {b['mean_max_diff']:.1e}")
    print(f"stacking {s['segments']:,} segments would need "
          f"{s['segments'] * s['dim'] * 8 / 2**30:.1f} GiB for the array alone")


if __name__ == "__main__":
    main()
