"""The packages' shape: no import cycle, and every zoo entry script runs."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {
    "sb3_pemaddpg": ROOT / "sb3_pemaddpg",
    "urban_uav": ROOT / "envs" / "urban_uav",
    "pemaddpg_zoo": ROOT / "zoo" / "pemaddpg_zoo",
}
SCRIPTS = sorted((ROOT / "zoo").glob("*.py"))
#: Folders of scripts that use the installed zoo and are not installed (they import each other by name).
SCRIPT_FOLDERS = {"paper": ROOT / "zoo" / "paper", "benchmarks": ROOT / "zoo" / "benchmarks"}
#: The commands among them (the others are modules the commands import).
COMMANDS = sorted(
    path
    for folder in SCRIPT_FOLDERS.values()
    for path in folder.glob("*.py")
    if 'if __name__ == "__main__":' in path.read_text()
)


def module_name(package: str, path: Path) -> str:
    parts = path.relative_to(PACKAGES[package]).with_suffix("").parts
    return ".".join((package, *parts[:-1])) if parts[-1] == "__init__" else ".".join((package, *parts))


def imported_modules(name: str, path: Path, modules: dict[str, Path] | set[str]) -> set[str]:
    """
    The modules among ``modules`` that module ``name`` (the file ``path``) imports, at any depth of its code
    (``TYPE_CHECKING`` blocks aside: they never run). ``import a.b`` imports ``a.b``; ``from a import b`` imports
    the module ``a.b`` when there is one, else ``a`` (where the name ``b`` is defined); relative imports
    (``from . import b``, ``from .b import c``, ``from .. import d``) are resolved against the module's package.
    """
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            node.body = []
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            source = node.module or ""
            if node.level:  # level 1: the module's package, 2: its parent, ...
                parts = package.split(".")
                source = ".".join([*parts[: len(parts) - node.level + 1], *([node.module] if node.module else [])])
            for alias in node.names:
                imported.add(f"{source}.{alias.name}" if f"{source}.{alias.name}" in modules else source)
    return {m for m in imported if m in modules and m != name}


def first_party_imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module -> the first-party modules it imports (:func:`imported_modules`)."""
    return {name: imported_modules(name, path, modules) for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]  # state 1: nxt is on the current path
            if nxt not in state and (cycle := visit(nxt, [*path, nxt])):
                return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [start])):
            return cycle
    return None


def test_find_cycle_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_module_imports_a_module_that_imports_it():
    modules = {module_name(pkg, path): path for pkg, root in PACKAGES.items() for path in root.rglob("*.py")}
    scripts = {path.stem: path for folder in SCRIPT_FOLDERS.values() for path in folder.glob("*.py")}
    assert not set(scripts) & set(modules), "a script shadows a package module"
    modules.update(scripts)
    graph = first_party_imports(modules)
    assert "pemaddpg_zoo.optimize" in graph["pemaddpg_zoo.train"]
    assert {"study_grid", "report", "pemaddpg_zoo.registry"} <= graph["compare"]
    assert find_cycle(graph) is None, find_cycle(graph)


#: Import edges (importer, imported) known to close a cycle, each with its reason: left out of the check below.
#: Empty: neither package has a cycle. An entry whose edge is gone fails the test, so that none outlives its cycle.
KNOWN_CYCLE_EDGES: dict[tuple[str, str], str] = {}


def test_imported_modules_resolves_relative_and_from_imports(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    files = {
        "pkg": package / "__init__.py",
        "pkg.a": package / "a.py",
        "pkg.sub": package / "sub" / "__init__.py",
        "pkg.sub.b": package / "sub" / "b.py",
        "pkg.sub.c": package / "sub" / "c.py",
    }
    files["pkg"].write_text("from pkg.sub import b\n")
    files["pkg.a"].write_text("from . import sub\nfrom .sub.c import NAME\nimport pkg.sub.b\n")
    files["pkg.sub"].write_text("NAME = 1\n")
    files["pkg.sub.b"].write_text("from .. import a\nfrom . import NAME\nfrom pkg import VERSION\n")
    files["pkg.sub.c"].write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import a\n")
    graph = first_party_imports(files)
    assert graph == {
        "pkg": {"pkg.sub.b"},
        "pkg.a": {"pkg.sub", "pkg.sub.c", "pkg.sub.b"},
        "pkg.sub": set(),
        "pkg.sub.b": {"pkg.a", "pkg.sub", "pkg"},
        "pkg.sub.c": set(),
    }
    assert find_cycle(graph) == ["pkg", "pkg.sub.b", "pkg"]


@pytest.mark.parametrize("package", ["sb3_pemaddpg", "pemaddpg_zoo"])
def test_no_import_cycle_within_the_library_or_the_zoo(package):
    modules = {module_name(package, path): path for path in PACKAGES[package].rglob("*.py")}
    graph = first_party_imports(modules)
    assert sum(map(len, graph.values())) > len(graph) // 2  # the imports were found
    for (importer, imported), reason in KNOWN_CYCLE_EDGES.items():
        if importer in graph:
            assert imported in graph[importer], f"stale KNOWN_CYCLE_EDGES entry {importer} -> {imported} ({reason})"
            graph[importer].discard(imported)
    cycle = find_cycle(graph)
    assert cycle is None, f"import cycle in {package}: {' -> '.join(cycle or [])}"


def test_the_installed_zoo_imports_neither_the_paper_nor_the_benchmarks():
    scripts = {path.stem: path for folder in SCRIPT_FOLDERS.values() for path in folder.glob("*.py")}
    assert {"compare", "study_grid", "sensitivity", "bench_env"} <= set(scripts)  # the folders were found
    zoo = {module_name("pemaddpg_zoo", path): path for path in PACKAGES["pemaddpg_zoo"].rglob("*.py")}
    graph = first_party_imports({**zoo, **scripts})
    wrong = {name: sorted(deps & set(scripts)) for name, deps in graph.items() if name in zoo and deps & set(scripts)}
    assert not wrong, f"installed modules import from zoo/paper or zoo/benchmarks: {wrong}"


def test_the_layout_page_has_one_row_per_zoo_module_paper_script_and_benchmark():
    page = (ROOT / "docs" / "layout.md").read_text()
    for title, folder in [("The zoo: `pemaddpg_zoo`", PACKAGES["pemaddpg_zoo"]), *SCRIPT_FOLDERS.items()]:
        heading = next(line for line in page.splitlines() if line.startswith("## ") and title in line)
        section = page.split(heading + "\n", 1)[1].split("\n## ", 1)[0]
        rows = re.findall(r"^\| `([\w.]+\.py)` \| \S", section, flags=re.MULTILINE)
        assert sorted(rows) == sorted(path.name for path in folder.glob("*.py")), f"docs/layout.md, {heading}"


def test_the_scripts_are_entry_points_only():
    for script in SCRIPTS:
        tree = ast.parse(script.read_text())
        code = [node for node in tree.body if not isinstance(node, (ast.Expr, ast.Import, ast.ImportFrom, ast.If))]
        assert not code, f"{script.name} holds code; put it in pemaddpg_zoo.{script.stem}"


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=[s.name for s in SCRIPTS])
def test_every_zoo_script_prints_its_help(script):
    result = subprocess.run(
        [sys.executable, str(script), "--help"], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith("usage:") and f"{script.name}" in result.stdout.splitlines()[0]


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS, ids=[c.name for c in COMMANDS])
def test_every_paper_and_benchmark_command_prints_its_help(command):
    # From another folder: a command finds its sibling modules beside it and the zoo where it is installed.
    result = subprocess.run(
        [sys.executable, str(command), "--help"], capture_output=True, text=True, cwd=command.parents[2], timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith("usage:") and f"{command.name}" in result.stdout.splitlines()[0]


def test_the_paper_and_benchmark_commands_are_found():
    names = {c.relative_to(ROOT / "zoo").as_posix() for c in COMMANDS}
    assert names == {
        "paper/compare.py",
        "paper/protocol_tests.py",
        "paper/report.py",
        "paper/sensitivity.py",
        "benchmarks/bench_api_vs_zoo.py",
        "benchmarks/bench_env.py",
        "benchmarks/bench_learn.py",
        "benchmarks/bench_onnx.py",
        "benchmarks/bench_train_step.py",
    }
