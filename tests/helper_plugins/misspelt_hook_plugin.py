"""A test plugin whose hook name is misspelt: pluggy's validation must catch it."""

from bayesmotion.hookspecs import hookimpl


@hookimpl
def bayesmotion_plugin():
    return []
