# @package _global_
# A user's 2-D keypoint detections lifted to 3-D:
#   bayesmotion experiment=keypoints_file keypoints.path=DETECTIONS keypoints.layout=BODY_25B
#     camera.path=calibration.toml camera.name=cam_01
# The prior is fitted on every clip of the source (the 17 `common` markers, turned every
# 30 degrees: a person may face any way), free to stand anywhere (prior.translation_std);
# one person's keypoints are followed through the frames and seen through the calibrated
# pinhole camera (OpenCV's lens model); Gauss-Newton minimises the confidence-weighted
# reprojection error plus the prior's energy. Writes the track in the calibration's world
# frame (metres) as sequences/NAME.npz, .trc, .bvh and .c3d, with the fitted figure. The
# world must have z up, or say which way is: camera.up=[x,y,z] (a camera's own frame, as
# OpenCV's stereo calibration gives: camera.up=[0,-1,0] for a level camera), and its
# lengths in metres, or say in what: camera.unit_m=0.001 for millimetres (anipose's often).
defaults:
  - override /observation: keypoints_2d
  - override /camera: pinhole
  - override /solver: gauss_newton

markers:
  set: common
segments:
  # Every frame of the user's file estimated (a last segment on the last frames).
  cover_end: true
  augment_angles_deg: [0, 30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 330]
prior:
  n_components: 50
  translation_std: 10.0
keypoints:
  format: openpose
  # The detections to lift: a folder of OpenPose JSON files, or a file of another format.
  path: ${bayesmotion.required:keypoints.path}
# The camera that filmed them: a calibration file and the camera's name in it.
camera:
  path: ${bayesmotion.required:camera.path}
analysis:
  figures: false
outputs:
  figure_fit: true
  formats: [npz, trc, bvh, c3d]
