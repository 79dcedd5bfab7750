"""The paper's analysis of what a single view can and cannot see (paper section 3).

For a Gaussian prior and a linear Gaussian observation the posterior covariance Q is exact
and independent of the data (Eq. 6), so how much each mode's uncertainty shrinks, and which
modes stay uncertain, is a property of the prior and the camera alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.inference import linear_gaussian
from bayesmotion.segments.cutting import SegmentLayout


@dataclass(frozen=True)
class PosteriorAnalysis:
    prior_variances: np.ndarray        # (K,) diagonal of Lam
    posterior_variances: np.ndarray    # (K,) diagonal of Q
    posterior_covariance: np.ndarray   # (K, K)
    log10_volume_ratio: float
    rigid_depth_share: np.ndarray      # (K,) share of each basis mode that is rigid depth

    @property
    def reduction(self) -> np.ndarray:
        """Posterior over prior variance per mode: 1 means the view tells nothing."""
        return self.posterior_variances / self.prior_variances

    def least_reduced(self, count: int) -> np.ndarray:
        """Indices of the ``count`` modes whose variance the observation reduces least."""
        return np.argsort(-self.reduction, kind="stable")[:count]

    def summary(self, count: int, basis: np.ndarray, layout: SegmentLayout,
                view_direction: np.ndarray) -> dict:
        """The JSON-ready findings: reductions, volume ratio, least-reduced modes, axes."""
        reduction = self.reduction
        # Modes are numbered from 1, as in the paper (and the figures).
        modes = [{"mode": int(k) + 1, "prior_variance": float(self.prior_variances[k]),
                  "posterior_variance": float(self.posterior_variances[k]),
                  "reduction": float(reduction[k]),
                  "rigid_depth_share": float(self.rigid_depth_share[k])}
                 for k in self.least_reduced(count)]
        eigenvalues, eigenvectors = np.linalg.eigh(self.posterior_covariance)
        axes = []
        for index in np.argsort(-eigenvalues)[:count]:
            direction = basis @ eigenvectors[:, index]
            # One standard deviation along the axis (a unit vector of the D coordinates)
            # moves a marker by sqrt(variance / (L M)) on average (RMS): for a rigid
            # translation, by exactly that.
            axes.append({"posterior_variance": float(eigenvalues[index]),
                         "marker_std_m": float(np.sqrt(max(eigenvalues[index], 0.0) / (
                             layout.n_frames * layout.n_markers))),
                         "rigid_depth_share": float(
                             rigid_depth_share(direction[:, None], layout, view_direction)[0])})
        return {
            "prior_variances": self.prior_variances.tolist(),
            "posterior_variances": self.posterior_variances.tolist(),
            "reduction": reduction.tolist(),
            "fraction_reduced_below_half": float(np.mean(reduction < 0.5)),
            "fraction_reduced_below_tenth": float(np.mean(reduction < 0.1)),
            "median_reduction": float(np.median(reduction)),
            "log10_volume_ratio": self.log10_volume_ratio,
            "least_reduced_modes": modes,
            "posterior_principal_axes": axes,
        }


def rigid_depth_share(basis: np.ndarray, layout: SegmentLayout,
                      view_direction: np.ndarray) -> np.ndarray:
    """For each column of ``basis (D, K)``, the share of its energy that is a rigid
    translation along the line of sight: every marker of every frame moved equally along
    ``view_direction`` (1 for a pure depth translation, 0 for none of it)."""
    direction = np.asarray(view_direction, dtype=np.float64)
    direction = direction / np.linalg.norm(direction)
    translation = np.tile(direction, layout.n_frames * layout.n_markers)
    translation /= np.linalg.norm(translation)
    along = translation @ basis
    return along**2 / np.sum(basis**2, axis=0)


def analyse_posterior(prior_cov: np.ndarray, design: np.ndarray, noise_var: np.ndarray,
                      basis: np.ndarray, layout: SegmentLayout,
                      view_direction: np.ndarray) -> PosteriorAnalysis:
    """Prior against posterior uncertainty for observation design ``A = P U``."""
    prior_cov = np.asarray(prior_cov, dtype=np.float64)
    lam = np.diag(prior_cov) if prior_cov.ndim == 1 else prior_cov
    post = linear_gaussian.posterior(design, lam, noise_var)
    return PosteriorAnalysis(
        prior_variances=np.diag(lam).copy(),
        posterior_variances=np.diag(post.covariance).copy(),
        posterior_covariance=post.covariance,
        log10_volume_ratio=linear_gaussian.log10_volume_ratio(lam, post.covariance),
        rigid_depth_share=rigid_depth_share(basis, layout, view_direction),
    )
