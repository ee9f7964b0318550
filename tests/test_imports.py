"""How the packages import each other: no circle, and a command line that loads only what it runs."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("etilc_ros", "etilc_sim", "etilc_msgs_py")
HEAVY = ("numpy", "scipy", "rclpy", "rosbags", "matplotlib", "pinocchio", "yaml")


def module_files(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """`package.module` -> its file, for every module of `packages` under `root`."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def _is_main_block(node: ast.stmt) -> bool:
    """`if __name__ == "__main__":` runs only when the file is the program, never on import."""
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Compare) and isinstance(test.left, ast.Name) and test.left.id == "__name__"
            and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in test.comparators))


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules `module` imports anywhere: at the top, in functions (deferred imports)
    and under `if TYPE_CHECKING:` alike; `from a import b` is the module `a.b` where there is one."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    todo: list[ast.AST] = [stmt for stmt in tree.body if not _is_main_block(stmt)]
    while todo:
        node = todo.pop()
        todo.extend(ast.iter_child_nodes(node))
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
    return {name for name in found if name in modules and name != module}


def import_circles(root: Path, packages: tuple[str, ...]) -> list[list[str]]:
    """Every set of modules that import each other in a circle (strongly connected, Tarjan)."""
    modules = module_files(root, packages)
    edges = {name: sorted(imports_of(name, path, modules)) for name, path in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                circles.append(sorted(group))

    for name in edges:
        if name not in index:
            visit(name)
    return circles


def test_no_module_is_in_an_import_circle() -> None:
    assert import_circles(REPO, PACKAGES) == []


def test_a_circle_through_a_deferred_or_type_checking_import_is_found(tmp_path: Path) -> None:
    """The check can fail: the command line, the launcher and its monitor as they once were."""
    package = tmp_path / "pkg"
    (package / "nodes").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "nodes" / "__init__.py").write_text("")
    (package / "cli.py").write_text("def cmd():\n    from pkg.launch import run\n")
    (package / "launch.py").write_text("def main():\n    from pkg.cli import cmd\n")
    (package / "nodes" / "monitor.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.launch import Processes\n")
    (package / "report.py").write_text("if __name__ == '__main__':\n    from pkg.cli import cmd\n")
    assert import_circles(tmp_path, ("pkg",)) == [["pkg.cli", "pkg.launch"]]
    (package / "launch.py").write_text("from pkg.nodes import monitor\n")
    (package / "nodes" / "monitor.py").write_text("from . import helpers\nfrom ..launch import x\n")
    (package / "nodes" / "helpers.py").write_text("")
    assert import_circles(tmp_path, ("pkg",)) == [["pkg.launch", "pkg.nodes.monitor"]]


PROBE = """
import json, sys
from etilc_ros.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as done:
    status = done.code
print(json.dumps({"status": status, "loaded": [m for m in %r if m in sys.modules]}))
"""


@pytest.mark.parametrize(("argv", "status"), [
    (["--help"], 0),
    (["offline", "--help"], 0),
    (["launch", "--config", "config/paper.yaml", "--domain-id", "300"], 64),
    (["offline", "--config", "config/paper.yaml", "--iterations", "0"], 64),
    (["sweep", "--config", "config/paper.yaml", "--seeds", "0-1", "--iterations", "0", "--json", "x.json"], 64),
    (["report", "--bogus"], 64),
])
def test_help_and_usage_errors_load_no_heavy_module(argv: list[str], status: int) -> None:
    """Each command imports its implementation only when it runs (bench/cli_startup.py times it)."""
    done = subprocess.run([sys.executable, "-c", PROBE % (HEAVY,), *argv], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result == {"status": status, "loaded": []}


def test_the_probe_sees_a_run_load_them(tmp_path: Path) -> None:
    """The same probe, for a command that runs: the offline experiment loads numpy and yaml."""
    short = tmp_path / "short.yaml"
    short.write_text("/**:\n  ros__parameters:\n    trial: {period_s: 1.0}\n", encoding="utf-8")
    done = subprocess.run([sys.executable, "-c", PROBE % (HEAVY,), "offline", "--config", "config/paper.yaml",
                           "--config", str(short), "--iterations", "1"], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["status"] == 0 and {"numpy", "yaml"} <= set(result["loaded"])
    assert "rclpy" not in result["loaded"]


def printed(probe: str) -> str:
    """What the Python code `probe` prints, run in a fresh interpreter from the repository."""
    result = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_a_law_on_more_than_two_joints_has_lapack_before_its_first_sample() -> None:
    """The sampled error of a 7-joint law solves by LAPACK: scipy.linalg is imported when the law
    is built (0.3 s), never at the loop's first sample, where it stalled a realtime iteration."""
    assert printed("import sys; from etilc_ros.config import load_config, make_law; "
                   "c = load_config(['config/panda.yaml']); "
                   "make_law(c.controller, c.shared); print('scipy.linalg' in sys.modules)") == "True"


def test_the_hold_imports_no_ros_client_library() -> None:
    assert printed("import etilc_ros.control.hold, sys; "
                   "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces')); "
                   "assert not bad, bad; print('clean')") == "clean"
