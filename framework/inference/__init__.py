"""The inference that no model names: the linear-Gaussian posterior, mixture components,
iterative solvers' starts, numerical derivatives, streamed PCA statistics and the sum of
observation models.
"""
