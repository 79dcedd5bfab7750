# @package _global_
# What `bayesmotion studio` opens without a PATH: the synthetic walk of synthetic_video seen
# through the edge sensors alone, no springs drawn from the truth (443 mm depth-aligned), for
# the user to correct in the page. The truth is known, so the page draws it as a ghost and
# shows the error live.
defaults:
  - synthetic_video

observations:
  springs:
    every_n_frames: 0
compare_without: []
