"""Metrics of the posterior: how well the run says it knows each joint, and whether it is
right to (what no other lifter reports).

``posterior_std``: each joint's posterior standard deviation, ``sqrt`` of the mean of its
three coordinates' variances (mm; the Laplace approximation at the estimate,
:mod:`bayesmotion.inference.laplace`). ``within_1sd`` and ``within_2sd``: the calibration,
the fraction of the true joints' coordinates that lie within one and two posterior standard
deviations of the estimate; a calibrated Gaussian posterior gives 0.683 and 0.954. Fewer
means overconfident (the truth outside what the posterior allows), more underconfident.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from bayesmotion import Metric, MetricContext, hookimpl


class PosteriorStd(Metric):
    """The mean of each joint's posterior standard deviation (mm)."""

    name: ClassVar[str] = "posterior_std"
    label: ClassVar[str] = "posterior std"
    capabilities: ClassVar[frozenset[str]] = frozenset({"posterior"})

    def per_joint(self, estimate: np.ndarray, truth: np.ndarray,
                  context: MetricContext) -> np.ndarray:
        std = np.sqrt(np.mean(context.posterior_std ** 2, axis=-1))        # (N, L, M)
        return std.mean(axis=1) * 1000.0

    def per_segment(self, estimate: np.ndarray, truth: np.ndarray,
                    context: MetricContext) -> np.ndarray:
        return self.per_joint(estimate, truth, context).mean(axis=1)


class _Within(Metric):
    """The fraction of true coordinates within ``k`` posterior standard deviations."""

    unit: ClassVar[str] = ""
    capabilities: ClassVar[frozenset[str]] = frozenset({"posterior"})
    k: ClassVar[float] = 1.0

    def _inside(self, estimate: np.ndarray, truth: np.ndarray,
                context: MetricContext) -> np.ndarray:
        error = np.abs(estimate - truth)
        inside = (error <= self.k * context.posterior_std).astype(np.float64)
        return np.where(np.isfinite(error), inside, np.nan)                  # (N, L, M, 3)

    def per_segment(self, estimate: np.ndarray, truth: np.ndarray,
                    context: MetricContext) -> np.ndarray:
        inside = self._inside(estimate, truth, context).reshape(len(estimate), -1)
        seen = np.isfinite(inside)
        return np.where(seen.any(axis=1), np.nansum(inside, axis=1)
                        / np.maximum(seen.sum(axis=1), 1), np.nan)

    def per_joint(self, estimate: np.ndarray, truth: np.ndarray,
                  context: MetricContext) -> np.ndarray:
        inside = self._inside(estimate, truth, context)
        seen = np.isfinite(inside)
        return np.where(seen.any(axis=(1, 3)), np.nansum(inside, axis=(1, 3))
                        / np.maximum(seen.sum(axis=(1, 3)), 1), np.nan)


class WithinOneStd(_Within):
    name: ClassVar[str] = "within_1sd"
    label: ClassVar[str] = "within 1 posterior std (calibrated: 0.683)"
    k: ClassVar[float] = 1.0


class WithinTwoStd(_Within):
    name: ClassVar[str] = "within_2sd"
    label: ClassVar[str] = "within 2 posterior std (calibrated: 0.954)"
    k: ClassVar[float] = 2.0


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [PosteriorStd, WithinOneStd, WithinTwoStd]
