"""Cold start: what a fresh process loads for a solve, and that the time it reports is the solve.

Each check runs in a fresh interpreter (a subprocess), where the kernels come from numba's
on-disk cache as they do for a user (``core/jit.py``); speed itself is measured in
``benchmarks/bench_startup.py``, never here.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import activeclass_ros

#: Where the package under test was imported from: the fresh interpreters import the same one.
SOURCE = Path(activeclass_ros.__file__).resolve().parents[1]

#: Modules a solve does not need: the scale-out engine (Dask, its progress bar), plotting,
#: rerun, numba's array maths with scipy's BLAS, which loading a cached kernel imported
#: through numba's target-context refresh before ``core/jit.py`` (~0.45 s of a cold start),
#: and coverage, which numba imports when installed (unless a measurement runs: the hook of
#: ``COVERAGE_PROCESS_START`` imports it in every process).
NOT_NEEDED = ("distributed", "dask", "tqdm", "matplotlib", "rerun", "scipy.linalg", "numba.np.arraymath",
              "numba.typed.typeddict") + (() if os.environ.get("COVERAGE_PROCESS_START") else ("coverage",))


def fresh(code: str, cwd: Path) -> dict:
    """Run ``code`` (which ends by printing one JSON line) in a fresh interpreter."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(SOURCE), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("arguments", [["medical", "-H", "8"], ["medical", "--solver", "mcts", "--samples", "200"],
                                       ["intruder", "--solver", "ams", "--samples", "50"]])
def test_a_solve_imports_only_what_its_solver_needs(arguments, tmp_path):
    """The second of two fresh solves (the first fills numba's cache where it lacks a kernel:
    compiling imports all of numba)."""
    code = ("import contextlib, io, json, sys\n"
            "from activeclass_ros.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as printed:\n"
            f"    assert main(['solve', *{arguments!r}, '--json']) == 0\n"
            "print(json.dumps({'record': json.loads(printed.getvalue()), 'modules': sorted(sys.modules)}))")
    fresh(code, tmp_path)
    out = fresh(code, tmp_path)
    loaded = [m for m in NOT_NEEDED if m in out["modules"]]
    assert loaded == [], f"a cold solve imported {loaded}"
    assert "numba" in out["modules"]  # it did run compiled kernels
    assert out["record"]["load_seconds"] > 0 and out["record"]["seconds"] > 0


@pytest.mark.parametrize("solver", ["exact", "mcts", "ams"])
def test_after_load_kernels_a_cold_decision_loads_no_kernel(solver, tmp_path):
    """``load_kernels`` loads every kernel the decision then runs, with its argument types: the
    timed decision adds no overload to any compiled kernel (no load, no compilation)."""
    out = fresh("import json, sys\n"
                "from numba.core.dispatcher import Dispatcher\n"
                "from activeclass_ros.core.solvers import PlannerSettings, load_kernels, make_planner\n"
                "from activeclass_ros.domains.scenarios import load_problem\n"
                "def overloads():\n"
                "    return {f'{m}.{n}': len(d.overloads) for m, mod in list(sys.modules.items())\n"
                "            if m.startswith('activeclass_ros')\n"
                "            for n, d in vars(mod).items() if isinstance(d, Dispatcher)}\n"
                "problem = load_problem('intruder')\n"
                f"settings = PlannerSettings({solver!r}, samples=300, seed=1)\n"
                "load_kernels(settings, problem)\n"
                "before = overloads()\n"
                "result = make_planner(settings, problem).plan(problem.root())\n"
                "print(json.dumps({'before': before, 'after': overloads(), 'action': result.action}))", tmp_path)
    assert out["action"] is not None
    grown = {k: (out["before"].get(k, 0), n) for k, n in out["after"].items() if n != out["before"].get(k, 0)}
    assert grown == {}, f"kernels loaded inside the timed decision: {grown}"


def test_the_kernel_sources_are_every_file_a_kernel_can_come_from():
    """``KERNEL_SOURCES`` (whose digest keys numba's cache, core/jit.py) holds every module that
    compiles a kernel and every package module such a module imports names from: a kernel's
    machine code holds the kernels it calls and the constants it reads."""
    from activeclass_ros.core.jit import KERNEL_SOURCES

    package = SOURCE / "activeclass_ros"
    compiling = {path for path in package.rglob("*.py") if "@njit(" in path.read_text()}
    imported = set()
    for path in compiling:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = path.parent
                for _ in range(node.level - 1):
                    base = base.parent
                imported.add(base.joinpath(*(node.module or "").split(".")).with_suffix(".py"))
    wanted = sorted(str(p.relative_to(package)) for p in compiling | imported | {package / "core" / "jit.py"})
    assert sorted(KERNEL_SOURCES) == wanted
