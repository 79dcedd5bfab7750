# @package _global_
# 2-D keypoints of held-out motion capture, as a detector would give them, lifted to 3-D:
# the test clip (the walk) stands 4 m in front of a level 1920 x 1080 pinhole camera (focal
# length 1500 px, about a 65 degree view; recording_camera), its BODY_25B keypoints drawn with
# 1.5 px noise growing as 1 / confidence, 5 % dropped and 2 % outliers with low
# confidence, written as OpenPose JSON and read back through the real reader. The lifting
# sees them through the same calibrated camera (camera=pinhole) with Gauss-Newton; the
# closed form runs with camera=weak_perspective observation=keypoints_2d_affine
# solver=closed_form. Scored with every metric of the field (mm).
defaults:
  - override /observation: keypoints_2d
  - override /camera: pinhole
  - override /recording_camera: pinhole
  - override /solver: gauss_newton

# The walk held out, as in the video experiments (split.mode=leave_one_out: every clip).
split:
  mode: named
  test: [walk]
markers:
  set: common
segments:
  augment_angles_deg: [0, 30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 330]
prior:
  n_components: 50
  translation_std: 10.0
keypoints:
  layout: BODY_25B
  synthetic:
    enabled: true
observation:
  std_px: 1.5
metrics: [pa_mpjpe, mpjpe_root_aligned, mpjpe, n_mpjpe, mpjve, acceleration_error,
          posterior_std, within_1sd, within_2sd]
analysis:
  figures: false
outputs:
  formats: [npz, trc, c3d]
