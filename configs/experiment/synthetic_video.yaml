# @package _global_
# The paper's section 4 on rendered video where the truth is known: the held-out clip is
# drawn by pyrender (cylinders, orthographic camera), turned into edge-sensor responses by
# the image pipeline, and its 3-D motion estimated from them with springs every 5 frames
# (drawn from the truth with 1 cm noise); a second solve without the springs shows what
# they bring (`without_springs` in results.json).
defaults:
  - /observation@observations.springs: springs
  - override /observation: edge_sensors
  - override /renderer: analytic_blur
  - override /video_renderer: pyrender
  - override /solver: scipy

split:
  mode: named
  test: [walk]
prior:
  n_components: 20
observations:
  springs:
    every_n_frames: 5
    std: 0.01
compare_without: [springs]
outputs:
  figure_fit: true
  formats: [npz, csv, c3d, bvh]
solver:
  # Each start costs up to a few seconds a segment on the edge-sensor energy; null runs
  # all 8 (prior mean, warm, 6 mirrors), about four times as long.
  max_starts: 2
