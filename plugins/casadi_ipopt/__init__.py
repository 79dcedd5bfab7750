"""The ``casadi_ipopt`` solver plugin: paper Eq. 7 with bone-length, hinge and floor
constraints, minimised by IPOPT (through CasADi) from several depth-mirrored starts.

Modules: :mod:`.constraints` (what is learnt from training data, and the constraints as
CasADi expressions), :mod:`.starts` (starting points), :mod:`.solver` (the NLP, its cache
and the plugin class).
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.casadi_ipopt.solver import (
    BoneLengthSource,
    CasadiIpoptConfig,
    CasadiIpoptSolver,
    ConstrainedSolution,
    Formulation,
)

__all__ = ["BoneLengthSource", "CasadiIpoptConfig", "CasadiIpoptSolver",
           "ConstrainedSolution", "Formulation", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``casadi_ipopt`` solver."""
    return [CasadiIpoptSolver]
