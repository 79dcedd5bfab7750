# @package _global_
# A fast experiment on four clips, for trying things out and for tests.
source:
  clips: [walk, run, jump, kick]
prior:
  n_components: 20
