"""The package's shape: benchmarks -> arl_jax -> envs; inside arl_jax, floors that import only
downward (the commands, then the run, the algorithm, the learners, and the base modules); no
import circle; and no function too long to read at once."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path, package: str) -> set[str]:
    """Modules of ``package`` that ``path`` imports anywhere (inside functions too), except under
    ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text())
    skipped = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING"
        for n in ast.walk(node)
    }
    out = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == package:
            if node.module == package:
                out |= {f"{package}.{alias.name}" for alias in node.names}
            else:
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names if alias.name.split(".")[0] == package}
    return out


def _modules(package: str) -> dict[str, Path]:
    """Every module of ``package``, subpackages' too, by dotted name."""
    out = {}
    for path in (ROOT / package).rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] != "__init__":
            out[".".join(parts)] = path
    return out


def _graph(package: str) -> dict[str, set[str]]:
    modules = _modules(package)
    return {name: _imports(path, package) & set(modules) for name, path in modules.items()}


# arl_jax's floors, lowest first: a module imports from its own floor or the ones below it only.
FLOORS = ["base", "learners", "algorithm", "run", "report", "commands"]
BASE = {"arl_jax.config", "arl_jax.scopes", "arl_jax.trees"}


def _floor(module: str) -> int:
    if module in BASE:
        return 0
    parts = module.split(".")
    return FLOORS.index(parts[1]) if len(parts) > 2 else FLOORS.index("commands")


def test_arl_jax_imports_only_downward_through_its_floors():
    up = [
        f"{module} ({FLOORS[_floor(module)]}) imports {imported} ({FLOORS[_floor(imported)]})"
        for module, imports in _graph("arl_jax").items()
        for imported in imports
        if _floor(imported) > _floor(module)
    ]
    assert not up, up


def test_the_folders_hold_what_they_name():
    modules = set(_modules("arl_jax"))
    assert {"arl_jax.learners.sac", "arl_jax.learners.rnd", "arl_jax.learners.discriminator"} <= modules
    assert {
        "arl_jax.algorithm.trainer",
        "arl_jax.algorithm.curriculum",
        "arl_jax.algorithm.buffer",
    } <= modules
    assert {"arl_jax.run.runner", "arl_jax.run.checkpoint", "arl_jax.run.run_dir"} <= modules
    assert {"arl_jax.train", "arl_jax.evaluate", "arl_jax.plot"} <= modules  # python -m arl_jax.<command>


def test_arl_jax_has_no_import_circle():
    graph = _graph("arl_jax")
    done, path = set(), []

    def visit(module):
        if module in path:
            pytest.fail("import circle: " + " -> ".join(path[path.index(module) :] + [module]))
        if module in done:
            return
        path.append(module)
        for imported in sorted(graph[module]):
            visit(imported)
        path.pop()
        done.add(module)

    for module in sorted(graph):
        visit(module)


def test_envs_never_import_the_trainer():
    for path in (ROOT / "envs").glob("*.py"):
        assert not _imports(path, "arl_jax"), f"{path.name} imports arl_jax"


def test_no_function_in_the_package_is_over_about_60_lines():
    long = []
    for path in [*(ROOT / "arl_jax").rglob("*.py"), *(ROOT / "envs").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.end_lineno - node.lineno + 1 > 65:
                long.append(
                    f"{path.name}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)"
                )
    assert not long, long
