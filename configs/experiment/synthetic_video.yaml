# @package _global_
# The paper's section 4 on rendered video where the truth is known: the held-out clip is
# drawn by pyrender (cylinders, orthographic camera), turned into edge-sensor responses by
# the image pipeline, and its 3-D motion estimated from them with springs every 5 frames
# (drawn from the truth with 1 cm noise) by gauss_newton from every start; a second solve
# without the springs shows what they bring (`without_springs` in results.json).
defaults:
  - /observation@observations.springs: springs
  - override /observation: edge_sensors
  - override /renderer: analytic_blur
  - override /video_renderer: pyrender
  - override /solver: gauss_newton

split:
  mode: named
  test: [walk]
prior:
  n_components: 20
# Solved to a relative decrease of 1e-6, not the solver's default 1e-9: the same estimate to
# 0.1 mm on the synthetic walk (176.3 mm with springs, 443.1 without, both ways) in 40 %
# fewer iterations, which the studio's re-solve after every click needs.
solver:
  tolerance: 1.0e-6
observations:
  springs:
    every_n_frames: 5
    std: 0.01
compare_without: [springs]
outputs:
  figure_fit: true
  formats: [npz, csv, c3d, bvh]
