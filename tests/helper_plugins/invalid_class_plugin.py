"""A test plugin module whose hook returns something that is not a plugin class."""

from bayesmotion.hookspecs import hookimpl


class NotAPlugin:
    name = "not_a_plugin"


@hookimpl
def bayesmotion_plugins():
    return [NotAPlugin]
