"""The house's rules, read off the code: layers and cycles (import-linter's contracts in
pyproject.toml), where function-local imports may stand, no private name crossing modules,
and the size of functions and modules."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "bridge"
SOURCES = sorted(PACKAGE.rglob("*.py"))
#: third-party libraries heavy or optional enough to be imported where they are used
LOCAL_OK = frozenset(
    "torch pandas pyarrow scipy matplotlib ray optuna pyrvo jupedsim shapely sumolib libsumo "
    "traci numba llvmlite tqdm networkx pyproj".split()
)
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 700


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(node: ast.AST, module: str) -> list[str]:
    """The absolute module names an import statement names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    return ["bridge" if node.level else node.module]  # (relative: within bridge)


def local_imports(tree: ast.Module) -> list[ast.AST]:
    """Import statements inside a function or class body (at any depth)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            found += [n for n in ast.walk(node) if isinstance(n, ast.Import | ast.ImportFrom)]
    return list({id(n): n for n in found}.values())


def bad_local_imports(source: str, module: str) -> list[str]:
    """``module: line name`` for each function-local import that is neither a heavy nor an
    optional third-party library (a bridge module, or the standard library)."""
    bad = []
    for node in local_imports(ast.parse(source)):
        for name in imported(node, module):
            top = name.split(".")[0]
            if top not in LOCAL_OK or top in sys.stdlib_module_names or top == "bridge":
                bad.append(f"{module}:{node.lineno} {name}")
    return bad


def private_crossings(source: str, module: str) -> list[str]:
    """``from bridge.x import _name`` where bridge.x is another module."""
    bad = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("bridge"):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    if node.module != module and alias.name != "_aot":
                        bad.append(f"{module}:{node.lineno} {node.module}.{alias.name}")
    return bad


def long_functions(source: str, module: str, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    return [
        f"{module}.{n.name} ({n.end_lineno - n.lineno + 1} lines)"
        for n in ast.walk(ast.parse(source))
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno - n.lineno + 1 > limit
    ]


def test_the_import_contracts_hold():
    """Layers point down, no cycle at any depth, policies independent, each library imported
    by its one adapter (pyproject.toml's [tool.importlinter])."""
    # (a process of its own: import-linter reconfigures logging, which silences bridge's)
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([lint, "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:]


def test_the_checks_see_what_they_guard():
    """Each rule flags a planted offence and passes its fixed twin."""
    planted = "import numpy\ndef f():\n    from bridge.sim import coupling\n    import json\n"
    assert bad_local_imports(planted, "bridge.core.x") == [
        "bridge.core.x:3 bridge.sim",
        "bridge.core.x:4 json",
    ]
    assert bad_local_imports("def f():\n    import pandas as pd\n", "bridge.x") == []
    assert private_crossings("from bridge.analysis.fcd import _per_row\n", "bridge.analysis.runs")
    assert not private_crossings("from bridge.analysis.fcd import per_row\n", "bridge.a")
    body = "def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES
    assert long_functions(body, "m") == [f"m.f ({MAX_FUNCTION_LINES + 1} lines)"]
    assert long_functions("def f():\n    pass\n", "m") == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: module_name(p))
def test_function_local_imports_only_for_heavy_or_optional_libraries(path):
    assert bad_local_imports(path.read_text(), module_name(path)) == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: module_name(p))
def test_no_private_name_is_imported_from_another_module(path):
    assert private_crossings(path.read_text(), module_name(path)) == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: module_name(p))
def test_functions_and_modules_are_short(path):
    text = path.read_text()
    assert long_functions(text, module_name(path)) == []
    assert len(text.splitlines()) <= MAX_MODULE_LINES


def test_every_subpackage_says_its_role():
    for init in sorted(PACKAGE.glob("*/__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc.split()) >= 20, f"{init.relative_to(ROOT)}: a paragraph"


def readme_tree(text: str) -> dict[str, set[str]]:
    """The README's picture of the package: ``{folder: {module names}}`` from the fenced
    block after the heading ``## The code``, one line a folder (``name/  mod, mod, ...``;
    a word before a colon is the folder's role, not a module)."""
    block = text.split("## The code", 1)[1].split("```text\n", 1)[1].split("```", 1)[0]
    tree = {}
    for line in block.splitlines():
        folder, _, rest = line.strip().partition("/")
        if not rest:
            continue
        names = rest.split(":", 1)[-1]
        tree[folder] = {w.strip(" ,.;()") for w in names.split()} - {""}
    return tree


def test_the_readme_s_picture_is_the_package():
    tree = readme_tree((ROOT / "README.md").read_text())
    actual = {
        d.name: {p.stem for p in d.glob("*.py") if p.stem != "__init__"}
        | {p.name for p in d.glob("*.md")}
        for d in PACKAGE.iterdir()
        if (d / "__init__.py").exists()
    }
    actual["bridge"] = {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    assert tree == actual


def test_the_picture_reader_sees_a_missing_module():
    text = "## The code\n\n```text\nbridge/  cli, __main__\ncore/  role: errors, config\n```\n"
    assert readme_tree(text) == {"bridge": {"cli", "__main__"}, "core": {"errors", "config"}}


#: what ``from bridge import ...`` gave before the package was split into layers
FLAT_EXPORTS = (
    "ConfigError Coupling Layout ON_ARRIVAL ModelConfig ModelDiverged OutputConfig PolicyConfig "
    "RunConfig StepRecord WorldConfig kinematic_world load_scenario resolve_scenario "
    "scenario_layout __version__"
).split()


def test_the_package_s_own_names_and_entry_points_still_work():
    import bridge

    missing = [name for name in FLAT_EXPORTS if not hasattr(bridge, name)]
    assert missing == [] and set(bridge.__all__) >= set(FLAT_EXPORTS) - {"__version__"}
    script = Path(sys.executable).with_name("bridge")
    for argv in ([str(script), "--help"], [sys.executable, "-m", "bridge", "--help"]):
        done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and "kinematic" in done.stdout
