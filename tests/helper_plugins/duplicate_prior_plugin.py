"""A test plugin that claims a name a built-in already has, and one hook with a typo."""

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.pca_gaussian import PcaGaussianPrior


class AnotherPca(PcaGaussianPrior):
    pass


@hookimpl
def bayesmotion_plugins():
    return [AnotherPca]
