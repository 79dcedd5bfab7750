"""Test plugins for the capability vocabulary: a misspelt word, an unknown requirement, and
a new word this module adds and uses."""

from typing import ClassVar

from bayesmotion import Capability, hookimpl
from bayesmotion.plugins.pca_gaussian import PcaGaussianPrior
from bayesmotion.plugins.scipy_solver import ScipySolver


class MisspeltPrior(PcaGaussianPrior):
    name: ClassVar[str] = "misspelt"
    capabilities: ClassVar[frozenset[str]] = frozenset({"gaussain", "sampling"})


class UnknownNeedSolver(ScipySolver):
    name: ClassVar[str] = "unknown_need"
    requires: ClassVar[dict] = {"prior": frozenset({"telepathy"})}


class UnknownRefusalSolver(ScipySolver):
    name: ClassVar[str] = "unknown_refusal"
    refuses: ClassVar[dict] = {"prior": frozenset({"telekinesis"})}


class MalformedRefusalSolver(ScipySolver):
    name: ClassVar[str] = "malformed_refusal"
    refuses: ClassVar[dict] = {"prior": "nonlinear_decode"}


class PerspectiveReadySolver(ScipySolver):
    """Requires a word that this module adds to the vocabulary."""

    name: ClassVar[str] = "perspective_ready"
    requires: ClassVar[dict] = {"observation": frozenset({"perspective"})}


@hookimpl
def bayesmotion_capabilities():
    return [Capability("observation", "perspective", "a pinhole camera's projection"),
            Capability("prior", "gaussian", "something else entirely"),
            Capability("nonsense_kind", "x", "?")]


@hookimpl
def bayesmotion_plugins():
    return [MisspeltPrior, UnknownNeedSolver, UnknownRefusalSolver, MalformedRefusalSolver,
            PerspectiveReadySolver]
