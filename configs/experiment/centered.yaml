# @package _global_
# Each segment centred on its own 3-D centroid: the prior no longer holds the figure's
# position, so the rigid-translation modes disappear from it.
segments:
  normalize: center
