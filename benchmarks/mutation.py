"""Mutation testing: how many planted bugs the test suite catches, and which it misses.

Two parts, each in a copy of the repository's tracked files (``git ls-files``) with
``PYTHONPATH`` pointing at the copy, so the working tree is never touched and the tests'
own subprocesses (``python -m bayesmotion ...``) import the mutated code too:

1. The named mutants: bugs that once passed the whole suite (issue 11), planted one at a
   time, each against the tests that must now catch it; with the same tests run on the
   unmutated copy first, which must pass.
2. cosmic-ray over the core modules: every mutation its operators make (an arithmetic or
   comparison operator swapped, a constant changed, a ``not`` removed, a ``break`` turned
   into ``continue``, ...), each run against the module's tests. Prints per module the
   mutants, how many the tests killed, the survivors (file, line, operator), and the kill
   rate; then the rate over all modules.

Run from the repository root with the mutation extra installed::

    pip install -e ".[test,mutation]"
    python benchmarks/mutation.py                      # both parts, the core modules
    python benchmarks/mutation.py --named-only         # part 1 only, about a minute
    python benchmarks/mutation.py --module framework/finite.py

A surviving mutant is either a missing test or an equivalent mutant (one that changes
nothing observable, such as ``<`` for ``<=`` where the two sides are never equal): the
listing says where to look.
"""

from __future__ import annotations

import argparse
import ast
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
PYTEST = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
#: The longest a module's tests may take on one mutant (they take seconds unmutated).
TIMEOUT_S = 120.0


@dataclass(frozen=True)
class NamedMutant:
    """A bug once missed by the whole suite: ``old`` replaced by ``new`` in ``path``."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


NAMED = (
    NamedMutant("pixel rows flipped in the conversion of a video's clicks (the figure "
                "comes out upside down)", "framework/imaging/camera.py",
                "z = self.centre[1] - (pixels[..., 1]", "z = self.centre[1] + (pixels[..., 1]",
                ("tests/test_springs.py", "tests/test_video_experiments.py")),
    NamedMutant("the closed form's grouping ignores per-segment noise",
                "framework/inference/linear_gaussian.py",
                "blob = key.tobytes() if same_noise else key.tobytes() + np.where(\n"
                "            mask[index], noise[index], 0.0).tobytes()",
                "blob = key.tobytes()", ("tests/test_closed_form.py",)),
    NamedMutant("a wrong extreme in the least-reduced-modes plot",
                "framework/outputs/plotting.py",
                '(mean - s * mode, "tab:blue"', '(mean - s * mean, "tab:blue"',
                ("tests/test_plots.py",)),
    NamedMutant("the most reduced modes drawn as the least reduced",
                "framework/pipeline/posterior_analysis.py",
                "np.argsort(-self.reduction", "np.argsort(self.reduction",
                ("tests/test_plots.py", "tests/test_analysis.py")),
)

#: The core modules and the tests that exercise them.
CORE = {
    "framework/finite.py": ("tests/test_finite.py",),
    "framework/outputs/run_directory.py": ("tests/test_run_directory.py",),
    "framework/config/checks.py": ("tests/test_config_checks.py",),
    "framework/data/input_files.py": ("tests/test_input_files.py",),
    "framework/inference/linear_gaussian.py": ("tests/test_linear_gaussian.py",
                                               "tests/test_closed_form.py"),
    "framework/pipeline/posterior_analysis.py": ("tests/test_analysis.py",),
    "framework/pipeline/evaluation.py": ("tests/test_metrics.py",),
    "framework/imaging/camera.py": ("tests/test_springs.py", "tests/test_analytic_blur.py"),
}


def copy_of_repository(into: Path) -> Path:
    """The tracked files of the repository under ``into/repo``, importable as installed:
    ``into/repo/site/bayesmotion`` is ``framework/``, holding ``plugins/`` and ``configs/``
    as ``bayesmotion.plugins`` and ``bayesmotion.configs`` (links, so that a mutant planted
    in ``framework/...`` is what is imported)."""
    files = subprocess.run(["git", "ls-files"], cwd=REPO, check=True, capture_output=True,
                           text=True).stdout.splitlines()
    root = into / "repo"
    for name in files:
        target = root / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, target)
    (root / "framework" / "configs").symlink_to(root / "configs", target_is_directory=True)
    (root / "framework" / "plugins").symlink_to(root / "plugins", target_is_directory=True)
    (root / "site").mkdir()
    (root / "site" / "bayesmotion").symlink_to(root / "framework", target_is_directory=True)
    return root


def environment(root: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root / "site"), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    env["BAYESMOTION_TEST_DATA"] = str(SHARED_DATA)
    env.pop("CI", None)
    return env


def run_tests(root: Path, tests: tuple[str, ...], timeout: float = 900) -> bool:
    """Whether ``tests`` pass in the copy at ``root``."""
    done = subprocess.run([*PYTEST, *tests], cwd=root, env=environment(root),
                          capture_output=True, text=True, timeout=timeout)
    return done.returncode == 0


def named_mutants(root: Path) -> list[tuple[str, bool]]:
    """Plant each named mutant and report whether its tests catch it."""
    outcomes = []
    for mutant in NAMED:
        path = root / mutant.path
        original = path.read_text()
        if mutant.old not in original:
            raise SystemExit(f"mutation.py: '{mutant.old}' is no longer in {mutant.path}; "
                             f"update the named mutant '{mutant.name}'")
        if not run_tests(root, mutant.tests):
            raise SystemExit(f"mutation.py: {' '.join(mutant.tests)} fail without a mutant")
        path.write_text(original.replace(mutant.old, mutant.new, 1))
        try:
            killed = not run_tests(root, mutant.tests)
        finally:
            path.write_text(original)
        outcomes.append((mutant.name, killed))
        print(f"  {'killed  ' if killed else 'SURVIVED'}  {mutant.name}  "
              f"({mutant.path}; {', '.join(mutant.tests)})", flush=True)
    return outcomes


def annotation_spans(path: Path) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Where ``path``'s type annotations are, as ((line, column), (end line, end column)):
    under ``from __future__ import annotations`` they are never evaluated, so a mutant
    there cannot change what the code does (an equivalent mutant), and is not run."""
    spans = []
    for node in ast.walk(ast.parse(path.read_text())):
        found = []
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            found.append(node.returns)
            arguments = node.args
            found += [a.annotation for a in (*arguments.posonlyargs, *arguments.args,
                                             *arguments.kwonlyargs, arguments.vararg,
                                             arguments.kwarg) if a is not None]
        elif isinstance(node, ast.AnnAssign):
            found.append(node.annotation)
        spans += [((n.lineno, n.col_offset), (n.end_lineno, n.end_col_offset))
                  for n in found if n is not None]
    return spans


def _changed_line(diff: str | None) -> str:
    """The mutated line of a unified diff, as ``old -> new``."""
    lines = (diff or "").splitlines()
    old = [line[1:].strip() for line in lines if line.startswith("-")
           and not line.startswith("---")]
    new = [line[1:].strip() for line in lines if line.startswith("+")
           and not line.startswith("+++")]
    return f"{old[0] if old else '?'}  ->  {new[0] if new else '?'}"


def cosmic_ray(root: Path, module: str, tests: tuple[str, ...], work: Path
               ) -> tuple[int, int, int, list[str]]:
    """cosmic-ray over ``module`` against ``tests``: (mutants run, killed, mutants in
    annotations not run, the survivors as ``file:line: old -> new``)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

    name = module.replace("/", "_").removesuffix(".py")
    config, session = work / f"{name}.toml", work / f"{name}.sqlite"
    # A mutant can make the tests hang (a lock that blocks, a loop that never ends): the
    # coreutils timeout ends them, and a test run that did not pass has killed its mutant.
    command = " ".join(["timeout", str(int(TIMEOUT_S)), *PYTEST, *tests])
    config.write_text(f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = {2 * TIMEOUT_S}\n'
                      f'excluded-modules = []\ntest-command = "{command}"\n\n'
                      f'[cosmic-ray.distributor]\nname = "local"\n')
    env = environment(root)

    def cosmic(*step: str) -> None:
        subprocess.run([sys.executable, "-m", "cosmic_ray.cli", *step], cwd=root, env=env,
                       check=True, capture_output=True, text=True)

    cosmic("init", str(config), str(session))
    spans = annotation_spans(root / module)
    annotated = 0
    with use_db(str(session), WorkDB.Mode.open) as db:
        for item in list(db.pending_work_items):
            if all(any(start <= tuple(m.start_pos) < end for start, end in spans)
                   for m in item.mutations):
                db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                                      output="in a type annotation"))
                annotated += 1
    cosmic("exec", str(config), str(session))
    mutants = killed = 0
    survivors = []
    with use_db(str(session), WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if (result.test_outcome == TestOutcome.INCOMPETENT
                    or result.worker_outcome == WorkerOutcome.SKIPPED):
                continue            # annotated, or a mutant that does not even import
            mutants += 1
            if result.is_killed:    # the tests failed, or timed out
                killed += 1
            else:
                line = item.mutations[0].start_pos[0]
                survivors.append(f"{module}:{line}: {_changed_line(result.diff)}")
    return mutants, killed, annotated, survivors


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--named-only", action="store_true",
                        help="plant the named mutants only (no cosmic-ray)")
    parser.add_argument("--module", action="append", default=None, metavar="PATH",
                        help=f"a core module to mutate (repeatable; default all: "
                             f"{', '.join(CORE)})")
    args = parser.parse_args(argv)
    modules = args.module or list(CORE)
    unknown = [m for m in modules if m not in CORE]
    if unknown:
        parser.error(f"not a core module with known tests: {', '.join(unknown)}")
    with tempfile.TemporaryDirectory(prefix="bayesmotion-mutation-") as folder:
        root = copy_of_repository(Path(folder))
        print("named mutants (issue 11):", flush=True)
        named = named_mutants(root)
        print(f"  {sum(k for _, k in named)} of {len(named)} killed", flush=True)
        if args.named_only:
            return 0 if all(k for _, k in named) else 1
        print("\ncosmic-ray over the core modules:", flush=True)
        total = total_killed = 0
        for module in modules:
            started = time.perf_counter()
            mutants, killed, annotated, survivors = cosmic_ray(root, module, CORE[module],
                                                               Path(folder))
            total, total_killed = total + mutants, total_killed + killed
            rate = killed / mutants if mutants else 1.0
            print(f"  {module}: {mutants} mutants run ({annotated} more in type annotations "
                  f"not run), {killed} killed, {len(survivors)} survived: kill rate "
                  f"{rate:.1%} ({time.perf_counter() - started:.0f} s)", flush=True)
            for survivor in survivors:
                print(f"      survived: {survivor}", flush=True)
        rate = total_killed / total if total else 1.0
        print(f"\nall core modules: {total} mutants, {total_killed} killed: kill rate "
              f"{rate:.1%}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
