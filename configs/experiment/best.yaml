# @package _global_
# The most accurate combination found for the default experiment (the 15 DeepMimic clips,
# leave-one-clip-out, orthographic markers with 5 mm noise): each segment solved by
# Gauss-Newton with the bone lengths and knee hinges learnt from the training clips, then
# every bone's depth sign chosen over the whole sequence (sequences.inference=bone_signs:
# the bones put back at their lengths, signs from a bone-vector prior, the way knees and
# elbows bend, time and the segments' own depths). About 13 s on 2 cores;
# benchmarks/sequences.py measures it beside the other combinations.
defaults:
  - override /solver: gauss_newton

solver:
  constraints: [bone_lengths, hinges]
sequences:
  inference: bone_signs
metrics: [mpjpe_depth_aligned, mpjpe, pa_mpjpe]
