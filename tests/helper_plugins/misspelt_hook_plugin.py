"""A test plugin whose hook name is misspelt: pluggy's validation must catch it."""

from framework.hookspecs import hookimpl


@hookimpl
def bayesmotion_plugin():
    return []
