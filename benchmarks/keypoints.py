"""Lifting 2-D keypoints: the README's tables, from the runs they describe.

    python benchmarks/keypoints.py [--synthetic] [--pose2sim] [--coverage] [--data ../shared/data]

``--synthetic``: experiment=keypoints on the held-out walk (a 1920 x 1080 pinhole camera 4 m
away, BODY_25B keypoints with 1.5 px noise, 5 % dropped, 2 % outliers, through OpenPose
JSON) for the closed form (weak perspective), gauss_newton and casadi_ipopt, with the PCA
Gaussian and the mixture prior: PA-MPJPE, MPJPE, the posterior's standard deviation and its
calibration (the fraction of true coordinates within one and two standard deviations;
calibrated: 0.683 and 0.954), and seconds.

``--pose2sim``: the real OpenPose detections of Pose2Sim's demo (two people, four calibrated
cameras): each person from each camera alone (with the median distance in pixels of the
track, seen through the camera, from the detections: results.json
``sequences.NAME.reprojection``), then fused from every camera, scored against the
four-camera triangulation (PA-MPJPE over the 16 joints both have), with the posterior's
mean standard deviation as cameras are added.

``--coverage``: how far the poses lifted are from every pose the prior was trained on: for
each (20 fps) frame of the held-out walk and of Pose2Sim's two people, the PA-MPJPE to the
nearest training frame (the DeepMimic clips and CMU's trials, over the 16 joints the
triangulation and the markers share).

Every number comes from ``bayesmotion`` runs as a user would start them (one process each,
results.json read back); the printed commands reproduce them.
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

#: The person each camera shows as P1 and P2, chosen as a user would: an index on the first
#: frame, or (camera 1, where P2 walks in on frame 10) the nearest to a pixel on a later frame.
PEOPLE = {
    "P1": {"01": ["person=0"], "02": ["person=0"], "03": ["person=0"], "04": ["person=1"]},
    "P2": {"01": ["person=nearest", "person_point=[425,818]", "person_frame=10"],
           "02": ["person=1"], "03": ["person=1"], "04": ["person=0"]},
}
SYNTHETIC = {
    "closed form, weak perspective": ["observation=keypoints_2d_affine",
                                      "camera=weak_perspective", "solver=closed_form"],
    "gauss_newton": [],
    "gauss_newton, bone lengths": ["solver.constraints=[bone_lengths]"],
    "casadi_ipopt, bone lengths and hinges": ["solver=casadi_ipopt",
                                              "solver.constraints=[bone_lengths,hinges]"],
}


def run(overrides: list[str]) -> tuple[dict, Path, float]:
    folder = Path(tempfile.mkdtemp(prefix="bayesmotion-bench-")) / "run"
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "bayesmotion", *overrides,
                           f"hydra.run.dir={folder}"], capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if done.returncode:
        raise SystemExit(f"failed: bayesmotion {' '.join(overrides)}\n{done.stderr[-1500:]}")
    return json.loads((folder / "results.json").read_text()), folder, seconds


#: CMU trials learnt with the DeepMimic clips (``sources.cmu``): subject 131's walks and
#: hop, subject 1's jumps (../shared/data/cmu).
CMU_TRAINING = ["131_01.bvh", "131_02.bvh", "131_03.bvh", "01_01.bvh"]


def cmu_training(data: Path, leave_out: str | None = None) -> list[str]:
    """The overrides that learn CMU's trials (but ``leave_out``) with the DeepMimic clips,
    every figure at the training mean's bone lengths."""
    paths = [str(data / "cmu" / name) for name in CMU_TRAINING if name != leave_out]
    return ["+source@sources.cmu=bvh", f"sources.cmu.paths=[{','.join(paths)}]",
            "markers.normalize_bones=true"]


def synthetic(data: Path) -> None:
    print("experiment=keypoints, walk held out (split.mode=named split.test=[walk]); "
          "PA-MPJPE over the test segments, and over the exported track's frames, each once")
    print(f"{'solver':40s} {'prior':13s} {'PA-MPJPE':>9s} {'track':>6s} {'MPJPE':>7s} "
          f"{'std':>6s} {'1 sd':>5s} {'2 sd':>5s} {'s':>6s}")
    for label, options in SYNTHETIC.items():
        for prior in ("pca_gaussian", "gmm"):
            extra = [] if prior == "pca_gaussian" else [
                "prior=gmm", "prior.n_components=50", "prior.translation_std=10.0"]
            results, _, seconds = run(["experiment=keypoints", "split.mode=named",
                                       "split.test=[walk]", *options, *extra])
            m = results["metrics"]["bayes"]
            std = m.get("posterior_std_mm", float("nan"))
            print(f"{label:40s} {prior:13s} {m['pa_mpjpe_mm']:9.1f} "
                  f"{results['track_metrics']['pa_mpjpe_mm']:6.1f} {m['mpjpe_mm']:7.1f} "
                  f"{std:6.1f} {m.get('within_1sd', float('nan')):5.2f} "
                  f"{m.get('within_2sd', float('nan')):5.2f} {seconds:6.1f}")
    # Every bone at its length by construction (the closed form and IPOPT refuse its
    # decode); with the detections as drawn, and without any detector noise.
    for label, options in (("gauss_newton", []), ("gauss_newton, no detector noise", [
            "keypoints.synthetic.noise_px=0", "keypoints.synthetic.missing_fraction=0",
            "keypoints.synthetic.outlier_fraction=0"])):
        results, _, seconds = run(["experiment=keypoints", "split.mode=named",
                                   "split.test=[walk]", "prior=bone_directions", *options])
        m = results["metrics"]["bayes"]
        print(f"{label:40s} {'bone_dirs':13s} {m['pa_mpjpe_mm']:9.1f} "
              f"{results['track_metrics']['pa_mpjpe_mm']:6.1f} {m['mpjpe_mm']:7.1f} "
              f"{m.get('posterior_std_mm', float('nan')):6.1f} "
              f"{m.get('within_1sd', float('nan')):5.2f} "
              f"{m.get('within_2sd', float('nan')):5.2f} {seconds:6.1f}")
    print("gauss_newton with bone lengths over four noise draws (seed=0..3), PA-MPJPE mm "
          "over the segments | over the track's frames: trained on the DeepMimic clips, and "
          "with CMU's trials too (sources.cmu, markers.normalize_bones=true)")
    more = cmu_training(data)
    print("  (and with contact too: solver.constraints=[bone_lengths,contact], each frame's "
          "lowest foot on the floor within 3 cm)")
    student_t = ["solver.constraints=[bone_lengths,hinges,contact]", "observation.noise=student_t"]
    rows = [(label + (", contact" if "contact" in constraints else ""),
             [f"solver.constraints=[{constraints}]", *options], 4)
            for label, options in (("DeepMimic", []), ("DeepMimic + CMU", more))
            for constraints in ("bone_lengths", "bone_lengths,contact")]
    # Eight draws: four put its mean just under 50 mm, which four more do not confirm.
    rows.append(("DeepMimic + CMU, hinges, contact, Student-t", [*student_t, *more], 8))
    # Every segment solved again from the blended track (sequences.inference=blend_restart).
    restart = ["sequences.inference=blend_restart"]
    rows += [("DeepMimic, bone lengths, blend_restart",
              ["solver.constraints=[bone_lengths]", *restart], 4),
             ("DeepMimic + CMU, hinges, contact, Student-t, blend_restart",
              [*student_t, *more, *restart], 8)]
    for name, options, n_draws in rows:
        draws = [run(["experiment=keypoints", "split.mode=named", "split.test=[walk]",
                      f"seed={seed}", *options])[0] for seed in range(n_draws)]
        row = [r["metrics"]["bayes"]["pa_mpjpe_mm"] for r in draws]
        track = [r["track_metrics"]["pa_mpjpe_mm"] for r in draws]
        print(f"  {name:58s} " + "  ".join(f"{v:6.1f}" for v in row)
              + f"   mean {np.mean(row):6.1f} | " + "  ".join(f"{v:6.1f}" for v in track)
              + f"   mean {np.mean(track):6.1f}")
    # The same choices on another subject's walk, never tuned on: CMU's 131_02 held out.
    print("Held out instead: CMU 131_02 (subject 131's walk; trained on DeepMimic and CMU's "
          "other three trials), seeds 0 and 1, PA-MPJPE mm over the segments | the track")
    others = [*cmu_training(data, leave_out="131_02.bvh"), "test_source=bvh", "split.test=[]",
              f"test_source.paths=[{data / 'cmu' / '131_02.bvh'}]"]
    for name, options in (("bone lengths, contact", ["solver.constraints=[bone_lengths,"
                                                      "contact]"]),
                          ("bone lengths, hinges, contact", [
                              "solver.constraints=[bone_lengths,hinges,contact]"]),
                          ("bone lengths, hinges, contact, Student-t", student_t),
                          ("the same, blend_restart", [*student_t, *restart])):
        draws = [run(["experiment=keypoints", f"seed={seed}", *others, *options])[0]
                 for seed in range(2)]
        row = [r["metrics"]["bayes"]["pa_mpjpe_mm"] for r in draws]
        track = [r["track_metrics"]["pa_mpjpe_mm"] for r in draws]
        print(f"  {name:45s} " + "  ".join(f"{v:6.1f}" for v in row) + " | "
              + "  ".join(f"{v:6.1f}" for v in track))


def triangulated(data: Path, person: str) -> tuple[np.ndarray, list[str]]:
    """The four-camera triangulation in the calibration's world (TRC (X, Y, Z) is the
    world's (y, z, x): pose2sim/README.md), with the layouts' keypoint names."""
    from bayesmotion.keypoints.pose2sim import calibration_world, layout_name
    from bayesmotion.plugins.trc import parse_trc

    path = data / "pose2sim" / "two_people" / f"triangulated_{person}.trc"
    markers, names, _, _ = parse_trc(path.read_text(), path)
    return calibration_world(markers), [layout_name(n) for n in names]


def pa_mpjpe(folder: Path, sequence: str, reference: np.ndarray, names: list[str],
             step: int) -> float:
    """PA-MPJPE (mm) of the run's track, as the reference's joints (the keypoints the
    markers make), on the reference's frames the track was resampled to."""
    from bayesmotion.keypoints.marker_map import keypoint_positions

    track = np.load(folder / "sequences" / f"{sequence}.npz")
    frames = np.arange(len(track["markers"])) * step
    keep = frames < len(reference)
    estimate, joints = keypoint_positions(track["markers"][keep], tuple(track["names"]),
                                          tuple(names))
    truth = reference[frames[keep]][:, [names.index(n) for n in joints]]
    return _pa_error_mm(estimate, truth)[0]


def _pa_error_mm(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, int]:
    """PA-MPJPE (mm) over the frames ``(T, J, 3)`` both have whole, and their count."""
    from bayesmotion.plugins.pose_metrics import similarity_align

    seen = np.isfinite(estimate).all(axis=(1, 2)) & np.isfinite(truth).all(axis=(1, 2))
    aligned = similarity_align(estimate[seen], truth[seen])
    return float(np.linalg.norm(aligned - truth[seen], axis=-1).mean() * 1000.0), int(seen.sum())


def _track(root: Path, person: str, camera: str):
    """One camera's track of ``person``, as the runs choose it, and its calibration."""
    from bayesmotion.imaging.calibration import read_calibration
    from bayesmotion.keypoints.formats import read_detections
    from bayesmotion.keypoints.tracking import follow_person

    calibration = read_calibration(root / "calibration.toml")[f"cam_{camera}"]
    detections = read_detections(root / "two_people" / f"cam{camera}", "openpose", "BODY_25B",
                                 max_frames=100_000, image_size=calibration.size)
    choice = dict(c.split("=", 1) for c in PEOPLE[person][camera])
    point = (None if "person_point" not in choice else
             [float(v) for v in choice["person_point"].strip("[]").split(",")])
    frame = int(choice["person_frame"]) if "person_frame" in choice else None
    return (follow_person(detections, f"cam{camera}", choice["person"], point, frame=frame),
            calibration)


def _agreed_confidence(root: Path, person: str) -> dict[str, np.ndarray]:
    """Each camera's confidences, zero where the other views outvote the detection."""
    from bayesmotion.imaging.triangulation import agreeing_views
    from bayesmotion.plugins.cameras import PinholeCamera, PinholeConfig

    tracks = {camera: _track(root, person, camera)[0] for camera in PEOPLE[person]}
    cameras = [PinholeCamera(PinholeConfig(path=str(root / "calibration.toml"),
                                           name=f"cam_{camera}")) for camera in tracks]
    length = min(t.n_frames for t in tracks.values())
    agreement = agreeing_views(cameras, np.stack([t.pixels[:length] for t in tracks.values()]),
                               np.stack([t.confidence[:length] for t in tracks.values()]),
                               15.0, 0.3)
    return {camera: np.where(keep, t.confidence[:length], 0.0)
            for (camera, t), keep in zip(tracks.items(), agreement.keep)}


def _tracked(root: Path, person: str, camera: str, names: list[str], n_frames: int,
             agreed: np.ndarray | None = None):
    """One camera's track of ``person`` (as the runs choose it): the undistorted,
    normalised image points ``(T, J, 2)`` of ``names``, their confidences (``agreed``: the
    track's confidences after the views agreed, to use instead) and ``[R | t]``."""
    import cv2

    track, calibration = _track(root, person, camera)
    index = [track.layout.index(n) for n in names]
    pixels = track.pixels[:n_frames][:, index]
    points = np.full(pixels.shape, np.nan)
    found = np.isfinite(pixels).all(axis=-1)
    points[found] = cv2.undistortPoints(pixels[found].reshape(-1, 1, 2), calibration.matrix,
                                        calibration.distortion).reshape(-1, 2)
    projection = np.hstack([calibration.rotation, calibration.translation.reshape(3, 1)])
    confidence = (track.confidence if agreed is None else agreed)[:n_frames][:, index]
    return points, confidence, projection


def direct_triangulation(data: Path, person: str, joints: list[str], n_frames: int,
                         agreed: bool = False) -> np.ndarray:
    """The yardstick: each joint on each frame triangulated from every camera's tracked
    detection (confidence >= 0.3), the confidence-weighted linear (DLT) solution, with no
    prior: ``(T, J, 3)``, NaN where fewer than two cameras saw it. ``agreed``: only the
    detections the views agree on (bayesmotion.imaging.triangulation.agreeing_views)."""
    root = data / "pose2sim"
    confidences = _agreed_confidence(root, person) if agreed else {}
    views = [_tracked(root, person, camera, joints, n_frames, confidences.get(camera))
             for camera in PEOPLE[person]]
    out = np.full((n_frames, len(joints), 3), np.nan)
    for t in range(n_frames):
        for j in range(len(joints)):
            rows = []
            for points, confidence, projection in views:
                if confidence[t, j] >= 0.3 and np.isfinite(points[t, j]).all():
                    x, y = points[t, j]
                    rows += [confidence[t, j] * (x * projection[2] - projection[0]),
                             confidence[t, j] * (y * projection[2] - projection[1])]
            if len(rows) >= 4:
                solution = np.linalg.svd(np.array(rows))[2][-1]
                out[t, j] = solution[:3] / solution[3]
    return out


def _projected(root: Path, reference: np.ndarray, names: list[str], camera: str) -> Path:
    """A folder of OpenPose JSON files (one person, ``camNN_*``): BODY_25B keypoints of
    ``reference`` projected through the camera, confidence 1 (0 where it has none)."""
    from bayesmotion.keypoints.layouts import BODY_25B
    from bayesmotion.keypoints.synthetic import write_openpose
    from bayesmotion.plugins.cameras import PinholeCamera, PinholeConfig

    projection = PinholeCamera(PinholeConfig(path=str(root / "calibration.toml"),
                                             name=f"cam_{camera}"))
    points = np.zeros((len(reference), len(BODY_25B.names), 3))
    for j, name in enumerate(BODY_25B.names):
        if name in names:
            pixels = projection.project(reference[:, names.index(name)])
            seen = np.isfinite(pixels).all(axis=-1)
            points[seen, j] = np.column_stack([pixels[seen], np.ones(int(seen.sum()))])
    return write_openpose(Path(tempfile.mkdtemp(prefix="bayesmotion-bench-")) / f"cam{camera}",
                          f"cam{camera}", points)


def pose2sim(data: Path) -> None:
    root = data / "pose2sim"
    base = ["experiment=keypoints_file", "keypoints.layout=BODY_25B", "keypoints.fps=60",
            f"camera.path={root / 'calibration.toml'}"]
    step = 3                                   # 60 fps detections, 20 fps experiment
    print("Pose2Sim demo, one camera at a time (experiment=keypoints_file), PA-MPJPE mm; with "
          "solver.constraints=[bone_lengths,contact]; and with hinges and Student-t noise too")
    robust = ["solver.constraints=[bone_lengths,hinges,contact]", "observation.noise=student_t"]
    more = cmu_training(data)
    choices = {"": [], ", contact": ["solver.constraints=[bone_lengths,contact]"],
               ", hinges, contact, Student-t": robust,
               ", the same with CMU's trials": [*robust, *more],
               ", and blend_restart": [*robust, *more, "sequences.inference=blend_restart"]}
    for label, extra in choices.items():
        for person, cameras in PEOPLE.items():
            reference, names = triangulated(data, person)
            row, pixels = [], []
            for camera, choice in cameras.items():
                path = root / "two_people" / f"cam{camera}"
                results, folder, _ = run([*base, f"keypoints.path={path}",
                                          f"camera.name=cam_{camera}",
                                          *[f"keypoints.{c}" for c in choice], *extra])
                row.append(pa_mpjpe(folder, f"cam{camera}", reference, names, step))
                pixels.append(results["sequences"][f"cam{camera}"]["reprojection"]["median_px"])
            print(f"  {person}{label}: "
                  + "  ".join(f"cam{c} {v:6.1f} ({px:4.1f} px)"
                              for c, v, px in zip(cameras, row, pixels)))
    print("The same with perfect detections: the reference itself projected through each "
          "camera (every keypoint it has, confidence 1), lifted the same way")
    for person in PEOPLE:
        reference, names = triangulated(data, person)
        row = [pa_mpjpe(run([*base, f"keypoints.path={_projected(root, reference, names, c)}",
                             f"camera.name=cam_{c}"])[1], f"cam{c}", reference, names, step)
               for c in PEOPLE[person]]
        print(f"  {person}: " + "  ".join(f"cam{c} {v:6.1f}" for c, v in zip(PEOPLE[person], row)))
    print("Fused (solver.formulation=segment), PA-MPJPE mm and the posterior's mean std; "
          "the views agreed first (keypoints.consensus.gate_px=15, the default) or not (null)")
    for noise, gate in (("gaussian", "15"), ("gaussian", "null"), ("student_t", "15"),
                        ("student_t", "null")):
        for person, cameras in PEOPLE.items():
            reference, names = triangulated(data, person)
            order = ["02", "03", "04", "01"]
            for count in range(1, 5):
                views = order[:count]
                first = views[0]
                options = [*base, "solver.formulation=segment", f"observation.noise={noise}",
                           f"keypoints.consensus.gate_px={gate}",
                           f"keypoints.path={root / 'two_people' / f'cam{first}'}",
                           f"camera.name=cam_{first}",
                           *[f"keypoints.{c}" for c in cameras[first]]]
                for camera in views[1:]:
                    key = f"observations.cam{camera}"
                    options += [f"+observation@{key}=keypoints_2d",
                                f"{key}.path={root / 'two_people' / f'cam{camera}'}",
                                f"{key}.camera_name=cam_{camera}", f"{key}.noise={noise}",
                                *[f"{key}.{c}" for c in cameras[camera]]]
                results, folder, seconds = run(options)
                std = results.get("uncertainty", {}).get(f"cam{first}", {}).get("mean_mm")
                error = pa_mpjpe(folder, f"cam{first}", reference, names, step)
                dropped = sum(sum(s["dropped"]) for c in results["view_consensus"]
                              for s in c["sequences"].values())
                print(f"  noise={noise}, gate_px={gate}, {person}, cameras "
                      f"{'+'.join(views)}: {dropped} detections dropped, PA-MPJPE "
                      f"{error:6.1f}, posterior std {std if std is None else round(std, 1)} "
                      f"mm, {seconds:.1f} s", flush=True)
    print("The yardstick: every camera's tracked detections triangulated directly (DLT), no "
          "prior, against the reference (PA-MPJPE mm, the same 16 joints)")
    from bayesmotion.keypoints.marker_map import KEYPOINT_MARKERS

    for agreed in (False, True):
        for person in PEOPLE:
            reference, names = triangulated(data, person)
            joints = [n for n in names if n in KEYPOINT_MARKERS]
            direct = direct_triangulation(data, person, joints, len(reference), agreed)
            error, frames = _pa_error_mm(direct, reference[:, [names.index(n) for n in joints]])
            print(f"  {'agreed views only' if agreed else 'every detection'}, {person}: "
                  f"{error:6.1f} ({frames} frames)")


def training_clips(overrides: list[str]) -> tuple[list, list]:
    """The first fold's training and test clips of the run ``overrides`` describe, loaded
    as a run loads them (markers mapped, bones normalised)."""
    from bayesmotion.pipeline.inputs import load_inputs, test_segments
    from bayesmotion.pipeline.runner import fold_models
    from bayesmotion.pipeline.selection import check_config, check_run_options, select_plugins
    from bayesmotion.plugin_manager import discover
    from bayesmotion.studio.loading import compose

    registry = discover()
    cfg = check_config(compose(overrides, registry), registry)
    plugins = select_plugins(cfg, registry)
    check_run_options(cfg, plugins, registry)
    models = fold_models(cfg, plugins, registry)
    inputs = load_inputs(cfg, plugins, registry, models.observes_images,
                         models.observation.name)
    fold, _ = test_segments(inputs, cfg)[0]
    return inputs.fold_clips(fold)


def nearest_training_mm(poses: np.ndarray, training: np.ndarray) -> np.ndarray:
    """Per pose ``(J, 3)`` of ``poses``, the PA-MPJPE (mm) to the nearest of ``training``'s."""
    from bayesmotion.plugins.pose_metrics import similarity_align

    return np.array([
        np.linalg.norm(similarity_align(training, np.broadcast_to(pose, training.shape))
                       - pose, axis=-1).mean(axis=1).min() * 1000.0 for pose in poses])


def coverage(data: Path) -> None:
    from bayesmotion.keypoints.marker_map import keypoint_positions

    _, names = triangulated(data, "P1")
    root = data / "pose2sim"
    print("Each frame's PA-MPJPE to the nearest training frame (mm): median (min to max)")

    def keypoints(clip):
        return keypoint_positions(clip.markers, tuple(clip.marker_names), tuple(names))

    def held_out(test, joints):
        return {clip.name: keypoints(clip)[0] for clip in test}

    def people(test, joints):
        return {person: triangulated(data, person)[0][::3][:, [names.index(j) for j in joints]]
                for person in PEOPLE}

    runs = [("held-out walk (experiment=keypoints)", ["experiment=keypoints"], held_out),
            ("Pose2Sim (experiment=keypoints_file)", [
                "experiment=keypoints_file", "keypoints.layout=BODY_25B", "keypoints.fps=60",
                f"keypoints.path={root / 'two_people' / 'cam02'}",
                f"camera.path={root / 'calibration.toml'}", "camera.name=cam_02"], people)]
    for label, overrides, queried in runs:
        train, test = training_clips([*overrides, *cmu_training(data)])
        poses = np.concatenate([keypoints(clip)[0] for clip in train])
        joints = keypoints(train[0])[1]
        for name, frames in queried(test, joints).items():
            near = nearest_training_mm(frames[np.isfinite(frames).all(axis=(1, 2))], poses)
            print(f"  {label}, {name}: {np.median(near):.1f} ({near.min():.1f} to "
                  f"{near.max():.1f}), {len(near)} frames against {len(poses)} training "
                  f"frames, {len(joints)} joints")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--synthetic", action="store_true")
    parser.add_argument("--pose2sim", action="store_true")
    parser.add_argument("--coverage", action="store_true")
    parser.add_argument("--data", type=Path,
                        default=Path(__file__).resolve().parents[1].parent / "shared" / "data")
    args = parser.parse_args()
    chosen = args.synthetic or args.pose2sim or args.coverage
    if args.synthetic or not chosen:
        synthetic(args.data)
    if args.pose2sim or not chosen:
        pose2sim(args.data)
    if args.coverage or not chosen:
        coverage(args.data)


if __name__ == "__main__":
    main()
