"""Motion data on its way in: clips of marker trajectories, the file-source base that
motion-file plugins build on, their cache, marker selection, bone lengths, resampling, axes,
and opening the user's files safely.
"""
