# @package _global_
# A user's own video (paper section 4): `bayesmotion experiment=video video.path=clip.mp4
# observations.springs.path=clicks.csv`. The prior is fitted on every clip of the source;
# the video's frames become edge-sensor responses, and the springs file (pixels: x the
# column, z the row; at least both ends of one stick on frame 0, as the paper's user gave
# one spring per marker) fixes the camera's scale and the figure's place. The outputs are
# those of synthetic_video without the metrics: the track, the fitted figure (BVH), Fig. 7
# and the side-by-side MP4.
defaults:
  - /observation@observations.springs: springs
  - override /observation: edge_sensors
  - override /renderer: analytic_blur
  - override /video_renderer: pyrender
  - override /solver: gauss_newton

video:
  source: file
prior:
  n_components: 20
# Solved to a relative decrease of 1e-6, not the solver's default 1e-9: the same estimate to
# 0.1 mm on the synthetic walk (176.3 mm with springs, 443.1 without, both ways) in 40 %
# fewer iterations, which the studio's re-solve after every click needs.
solver:
  tolerance: 1.0e-6
observations:
  springs:
    units: pixels
    std: 2.0
analysis:
  figures: false
outputs:
  figure_fit: true
  formats: [npz, csv, c3d, bvh]
segments:
  # Every frame of the user's file estimated (a last segment on the last frames).
  cover_end: true
