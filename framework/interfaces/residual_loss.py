"""Heavy-tailed observation noise: the Student-t likelihood of grouped residuals.

Why: a pose detector's keypoints are mostly within a few pixels of the joint, but now and
then one is tens of pixels off (an occluded hip, a knee taken for the other one) with a
confidence that does not say so. Under Gaussian noise such a keypoint pulls the estimate by
as much as every good view pushes back (measured on Pose2Sim's four cameras: the fused
hips 45 mm from the triangulation, which drops those views). The Student-t density has
the Gaussian's centre and polynomial tails, so a residual far outside the noise costs
only the logarithm of its size, and the solution follows the views that agree.

For one group of ``g`` whitened residuals ``r`` (``g = 2``: a keypoint's two pixel
coordinates, so the loss does not depend on the image's axes) with ``s = |r|^2`` and
``nu`` degrees of freedom, the negative log density is, up to a constant,

    rho(s) = (nu + g) / 2 * log(1 + s / nu)          (-> s / 2 as nu -> infinity)

Its gradient is ``w J^T r`` with the weight ``w = 2 rho'(s) = (nu + g) / (nu + s)``: the
Gaussian's gradient with every group reweighted, so a Gauss-Newton solver takes
``J^T w W J`` as its curvature (iteratively reweighted least squares; the term dropped,
``4 rho''(s) (J^T r)(J^T r)^T``, is negative semidefinite and would make the curvature
indefinite beyond ``s = nu``, where the group is already discounted) and checks its steps
on the exact ``rho``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StudentT:
    """``rho(s) = (dof + group) / 2 * log(1 + s / dof)`` per group of ``group``
    consecutive residuals; ``dof`` > 0 (small: heavy tails; large: nearly Gaussian)."""

    dof: float
    group: int = 1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dof) and self.dof > 0):
            raise ValueError(f"the Student-t's degrees of freedom must be finite and > 0, "
                             f"got {self.dof}")
        if int(self.group) < 1:
            raise ValueError(f"a residual group holds at least one value, got {self.group}")

    def _squares(self, whitened: np.ndarray) -> np.ndarray:
        """``s (N, R / group)``: each group's squared whitened residual."""
        n, r = whitened.shape
        if r % self.group:
            raise ValueError(f"{r} residuals do not split into groups of {self.group}")
        return np.sum(whitened.reshape(n, r // self.group, self.group) ** 2, axis=2)

    def energy(self, whitened: np.ndarray) -> np.ndarray:
        """``(N,)``: the summed ``rho`` of each row's groups (0 for a group of zeros: an
        unobserved value's whitened residual is 0)."""
        coefficient = 0.5 * (self.dof + self.group)
        return coefficient * np.sum(np.log1p(self._squares(whitened) / self.dof), axis=1)

    def weights(self, whitened: np.ndarray) -> np.ndarray:
        """``(N, R)``: each value's weight ``(dof + group) / (dof + s)`` (its group's)."""
        weight = (self.dof + self.group) / (self.dof + self._squares(whitened))
        return np.repeat(weight, self.group, axis=1)
