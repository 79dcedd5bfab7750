"""Capabilities: one vocabulary of what a plugin can do, and the combination checks.

A plugin declares ``capabilities`` (the words it offers), ``requires`` (per other kind,
the words it needs from the plugin selected there) and ``refuses`` (per other kind, the
words it cannot work with: a solver that needs the prior's decode to be linear refuses
``nonlinear_decode``). Every word comes from one vocabulary,
:data:`BUILT_IN` plus what plugins add through the hook ``bayesmotion_capabilities``, so a
misspelt word (``"gaussain"``) makes its plugin broken, naming the word, instead of
silently never matching. The checks then refuse an impossible combination before any work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from bayesmotion.errors import CapabilityError
from bayesmotion.interfaces import KINDS, Plugin


@dataclass(frozen=True)
class Capability:
    """A word of the vocabulary: what a plugin of ``kind`` that declares ``name`` offers."""

    kind: str
    name: str
    meaning: str


BUILT_IN: tuple[Capability, ...] = (
    Capability("source", "markers", "clips of 3-D marker trajectories"),
    Capability("source", "sticks", "clips carry the sticks that join their markers"),
    Capability("prior", "gaussian", "one Gaussian over the coefficients (gaussian_mixture() "
                                    "with C = 1)"),
    Capability("prior", "gaussian_mixture", "gaussian_mixture() is the exact prior"),
    Capability("prior", "sampling", "sample() draws coefficients"),
    Capability("prior", "density", "log_density() is a normalised log density"),
    Capability("prior", "gradient", "energy_gradient() is analytic"),
    Capability("prior", "casadi", "casadi_energy() gives the energy as a CasADi expression"),
    Capability("prior", "partial_fit", "partial_fit() learns from a stream of chunks"),
    Capability("prior", "nonlinear_decode", "decode() is not mean_ + basis_ @ coeffs: "
                                            "decode_jacobian() gives its Jacobian, basis_ "
                                            "is only its linearisation at the mean"),
    Capability("observation", "linear", "y = P x + e with a constant matrix()"),
    Capability("observation", "gaussian_noise", "independent Gaussian noise of noise_std() "
                                                "per observed value"),
    Capability("observation", "gradient", "an analytic Jacobian: jacobian(), or the matrix "
                                          "of a linear model"),
    Capability("observation", "casadi", "f(x) as a CasADi expression: casadi_predict(), or "
                                        "the matrix of a linear model"),
    Capability("observation", "linearised", "linearised() gives a linear Gaussian stand-in "
                                            "(the starts of iterative solvers)"),
    Capability("observation", "images", "observes video frames, given through bind()"),
    Capability("renderer", "images", "render() draws grey images"),
    Capability("renderer", "sensors", "responses() predicts edge-sensor responses"),
    Capability("renderer", "gradient", "responses_jacobian() is analytic"),
    Capability("renderer", "casadi", "casadi_responses() gives the responses as a CasADi "
                                     "expression"),
    Capability("camera", "affine", "pixels = A x + b with a constant affine() once fitted: "
                                   "an observation through it is linear"),
    Capability("camera", "casadi", "casadi_project() gives the projection as a CasADi "
                                   "expression"),
    Capability("camera", "rays", "rays() back-projects pixels to world lines: several "
                                 "views' detections are triangulated and checked against "
                                 "each other (keypoints.consensus)"),
    Capability("solver", "iterative", "minimises the energy of Eq. 7 step by step"),
    Capability("solver", "multi_start", "starts from several points and keeps the best"),
    Capability("solver", "constraints", "honours constraints (bone lengths, joint limits)"),
    Capability("solver", "batched", "solves all segments in one batched computation"),
    Capability("solver", "exact", "the exact posterior, not an approximation"),
    Capability("solver", "warm_start", "solve(..., initial=coeffs) starts from the "
                                       "caller's coefficients (an interactive session's "
                                       "last solution, sequences.inference=blend_restart's "
                                       "blended track)"),
    Capability("metric", "depth_aligned", "leaves out the rigid offset along the line of "
                                          "sight, which a single view cannot see"),
    Capability("metric", "posterior", "scores the posterior standard deviations "
                                      "(MetricContext.posterior_std), computed only where "
                                      "the estimate has them"),
    Capability("exporter", "markers", "writes the marker track"),
    Capability("exporter", "body", "writes the fitted cylinder figure (outputs.figure_fit)"),
)


class Vocabulary:
    """The capability words per plugin kind, with their meanings."""

    def __init__(self, words: Iterable[Capability] = BUILT_IN) -> None:
        self._words: dict[str, dict[str, str]] = {kind: {} for kind in KINDS}
        for word in words:
            problem = self.add(word)
            if problem:
                raise ValueError(problem)

    def add(self, word: object) -> str | None:
        """Add one word; why it cannot be added (not a :class:`Capability`, an unknown
        kind, not an identifier, the same word with another meaning), or None."""
        if not isinstance(word, Capability):
            return f"{word!r} is not a bayesmotion.Capability"
        if word.kind not in self._words:
            return (f"capability '{word.name}' is for an unknown plugin kind '{word.kind}' "
                    f"(kinds: {', '.join(KINDS)})")
        if not (isinstance(word.name, str) and word.name.isidentifier()):
            return f"capability {word.name!r} must be an identifier string"
        known = self._words[word.kind].get(word.name)
        if known is not None and known != word.meaning:
            return (f"{word.kind} capability '{word.name}' already means '{known}'")
        self._words[word.kind][word.name] = str(word.meaning)
        return None

    def words(self, kind: str) -> dict[str, str]:
        """``word -> meaning`` for plugins of ``kind``."""
        return dict(self._words[kind])

    def unknown(self, kind: str, declared: Iterable[str]) -> list[str]:
        """The declared words that are not in the vocabulary of ``kind``, sorted."""
        return sorted(set(declared) - set(self._words.get(kind, {})))

    def problem(self, cls: type[Plugin]) -> str | None:
        """Why the words ``cls`` declares or requires are not all known, or None."""
        unknown = self.unknown(cls.kind, cls.capabilities)
        if unknown:
            return (f"{cls.__name__} declares unknown {cls.kind} capabilities "
                    f"{_listing(unknown)}; known: {_listing(self._words[cls.kind])}")
        for verb, wanted in (("requires", cls.requires), ("refuses", cls.refuses)):
            for other, needed in wanted.items():
                unknown = self.unknown(other, needed)
                if unknown:
                    return (f"{cls.__name__} {verb} unknown {other} capabilities "
                            f"{_listing(unknown)}; known: {_listing(self._words[other])}")
        return None


def combination_problems(selected: Mapping[str, type[Plugin]],
                         registry: Any = None) -> list[str]:
    """Every unmet requirement among the selected plugins (kind -> class), as sentences.

    A plugin's ``requires`` maps another kind to the capabilities it needs from the plugin
    selected for that kind. Each problem names both plugins and the missing capabilities,
    and, given the ``registry``, the installed plugins of that kind that have them.
    """
    problems = []
    for kind, cls in selected.items():
        for other_kind, needed in cls.requires.items():
            other = selected.get(other_kind)
            if other is None:
                problems.append(f"{kind} '{cls.name}' needs a {other_kind} plugin with "
                                f"{_listing(needed)}, but no {other_kind} is selected")
                continue
            missing = frozenset(needed) - frozenset(other.capabilities)
            if missing:
                offered = _listing(other.capabilities) if other.capabilities else "none"
                problems.append(
                    f"{kind} '{cls.name}' cannot work with {other_kind} '{other.name}': "
                    f"it needs {_listing(missing)}, which '{other.name}' does not declare "
                    f"(it declares: {offered})" + _having(registry, other_kind, needed))
        for other_kind, refused in getattr(cls, "refuses", {}).items():
            other = selected.get(other_kind)
            clash = frozenset(refused) & frozenset(getattr(other, "capabilities", ()))
            if other is not None and clash:
                problems.append(
                    f"{kind} '{cls.name}' cannot work with {other_kind} '{other.name}': "
                    f"'{other.name}' declares {_listing(clash)}, which '{cls.name}' refuses")
    return problems


def _having(registry: Any, kind: str, needed: Iterable[str]) -> str:
    """``; installed KINDs that have them: A, B`` (what to choose instead), or nothing."""
    if registry is None:
        return ""
    try:
        names = [name for name in registry.names(kind)
                 if frozenset(needed) <= frozenset(registry.get(kind, name).capabilities)]
    except Exception:          # noqa: BLE001 - a hint only: never hide the refusal itself
        return ""
    return f"; installed {kind} plugins that have them: {', '.join(names)}" if names else ""


def check_combination(selected: Mapping[str, type[Plugin]], registry: Any = None) -> None:
    """Raise :class:`CapabilityError` naming every unmet requirement, if there is one (with
    ``registry``, the plugins that would meet it)."""
    problems = combination_problems(selected, registry)
    if problems:
        raise CapabilityError("impossible plugin combination: " + "; ".join(problems))


def _listing(capabilities: Iterable[str]) -> str:
    names = sorted(capabilities)
    return ", ".join(f"'{name}'" for name in names)


def fitting_renderer(registry, observation: type[Plugin]) -> str | None:
    """The first installed renderer (by name) with what ``observation`` needs of one, or
    None where it needs none (or none fits: the check then names what is missing)."""
    needed = frozenset(observation.requires.get("renderer", ()))
    if not needed:
        return None
    for name in registry.names("renderer"):
        if needed <= frozenset(registry.get("renderer", name).capabilities):
            return name
    return None


def compatibility_matrix(registry) -> list[tuple[str, str, str, list[str]]]:
    """Every (prior, observation, solver) combination of the installed plugins, with the
    reasons it is refused (an empty list: it runs). An observation that predicts through a
    renderer is checked with the first installed renderer that fits it
    (:func:`fitting_renderer`)."""
    rows = []
    for prior in registry.names("prior"):
        for observation in registry.names("observation"):
            observation_cls = registry.get("observation", observation)
            renderer = fitting_renderer(registry, observation_cls)
            for solver in registry.names("solver"):
                selected = {"prior": registry.get("prior", prior),
                            "observation": observation_cls,
                            "solver": registry.get("solver", solver)}
                if renderer is not None:
                    selected["renderer"] = registry.get("renderer", renderer)
                rows.append((prior, observation, solver, combination_problems(selected)))
    return rows
