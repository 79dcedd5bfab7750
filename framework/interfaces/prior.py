"""Prior plugins: probability models of motion segments, learnt from training segments."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from bayesmotion.interfaces.base import Plugin

if TYPE_CHECKING:
    from bayesmotion.segments.cutting import SegmentLayout


@dataclass(frozen=True)
class GaussianMixture:
    """A mixture of Gaussians over a prior's coefficients: what exact solvers need.

    Shapes: ``weights (C,)`` summing to one, ``means (C, K)``, ``covariances (C, K, K)``.
    A single Gaussian is the mixture with C = 1. ``estimate`` is the point estimate the
    prior wants solvers to report from the mixture posterior: ``"map"`` (the mean of the
    heaviest posterior component) or ``"mmse"`` (the posterior mixture mean).
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    estimate: str = "map"


class Prior(Plugin):
    """A prior over segments ``x in R^D`` through coefficients: ``x = mean_ + basis_ @ coeffs``.

    Like a scikit-learn estimator, ``fit`` learns the state (``mean_ (D,)``, ``basis_ (D, K)``,
    ``variances_ (K,)`` for Gaussian priors) and returns ``self``. Capabilities a prior may
    declare: ``"gaussian"`` (one Gaussian, ``gaussian_mixture()`` has C = 1),
    ``"gaussian_mixture"`` (``gaussian_mixture()`` is exact), ``"sampling"``, ``"density"``,
    ``"partial_fit"`` (:meth:`partial_fit` learns from a stream of chunks: the runner's
    ``segments.fit_chunk`` needs it), and the forms some solvers use: ``"gradient"`` (an
    analytic ``energy_gradient``) and ``"casadi"`` (``casadi_energy``), the protocols of
    :mod:`bayesmotion.inference.forms`, which this interface does not carry.
    """

    kind: ClassVar[str] = "prior"

    mean_: np.ndarray
    basis_: np.ndarray

    @abstractmethod
    def fit(self, segments: np.ndarray, rng: np.random.Generator) -> "Prior":
        """Learn the prior from training segments ``(N, D)``; return ``self``."""

    def partial_fit(self, segments: np.ndarray, rng: np.random.Generator | None = None
                    ) -> "Prior":
        """Optional: learn from one more chunk of training segments ``(n, D)``; return
        ``self``.

        Like scikit-learn's ``partial_fit``: successive calls see successive chunks of one
        training set, and after each call the prior is fitted on every segment seen so far,
        as :meth:`fit` would be on them stacked, while holding only what it needs to go on
        (not the segments). A prior that provides it declares the capability
        ``"partial_fit"``; the others refuse with this error.
        """
        raise NotImplementedError(
            f"prior '{self.name}' cannot be fitted from a stream of segments (it does not "
            f"declare 'partial_fit'); fit it on all the segments with fit()")

    @abstractmethod
    def log_density(self, coeffs: np.ndarray) -> np.ndarray:
        """Log density of coefficients ``(N, K)`` under the prior, ``(N,)``."""

    @abstractmethod
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` draws of coefficients from the prior, ``(n, K)``."""

    def energy(self, coeffs: np.ndarray) -> np.ndarray:
        """``-log p(coeffs)`` up to a constant, per row: the prior term of paper Eq. 7."""
        return -self.log_density(coeffs)

    def gaussian_mixture(self) -> GaussianMixture:
        """The prior over coefficients as a Gaussian mixture, for exact solvers."""
        raise NotImplementedError(f"prior '{self.name}' is not a Gaussian or mixture")

    def learnt_arrays(self) -> dict[str, np.ndarray]:
        """What the prior learnt beyond ``mean_`` and ``basis_``, by name, for the run's
        outputs: each is checked finite after the fit and listed in results.json's prior
        entry. Two names the framework also draws from: ``variances (K,)``, each
        coefficient's prior variance (``prior.npz``), and ``singular_values``, those of
        the centred training segments in decreasing order (``prior.npz``, the spectrum
        figure, the explained variance). The default: none."""
        return {}

    def min_fit_segments(self) -> int:
        """The fewest training segments one fit (or one :meth:`partial_fit` chunk) can
        learn from with this config: ``segments.fit_chunk`` is refused below it before any
        work. The default: 2, the fewest a variance needs."""
        return 2

    @property
    def n_components(self) -> int:
        """K, the number of coefficients."""
        return int(self.basis_.shape[1])

    def encode(self, segments: np.ndarray) -> np.ndarray:
        """Coefficients of segments ``(N, D)`` by orthogonal projection on the basis."""
        return (np.asarray(segments) - self.mean_) @ self.basis_

    def decode(self, coeffs: np.ndarray) -> np.ndarray:
        """Segments ``(N, D)`` from coefficients ``(N, K)``."""
        return self.mean_ + np.asarray(coeffs) @ self.basis_.T

    def prepare(self, layout: SegmentLayout) -> None:
        """Optional: learn what the segments' layout says before :meth:`fit` (the frames,
        the markers, the sticks joining them); the runner calls it first. A prior whose
        coefficients describe the figure's bones needs it; the default: nothing."""

    def decode_jacobian(self, coeffs: np.ndarray) -> np.ndarray:
        """``(N, D, K)``: the derivative of :meth:`decode` at each row of ``coeffs``.

        ``basis_`` for every row here; a prior that declares ``"nonlinear_decode"``
        overrides it (and the solvers that take a prior's Jacobian call it only then)."""
        coeffs = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
        return np.broadcast_to(self.basis_, (len(coeffs),) + self.basis_.shape)
