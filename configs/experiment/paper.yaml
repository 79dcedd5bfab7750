# @package _global_
# The paper's choices, spelt out: world coordinates (the figure's translation is kept, so
# the least observable mode is a rigid translation along the line of sight), training data
# plus one copy turned by 90 degrees, 10-frame segments every 5 frames, K = 50.
segments:
  length: 10
  stride: 5
  normalize: none
  augment_angles_deg: [0, 90]
prior:
  n_components: 50
