"""Imports stay acyclic (DESIGN section 1): offboard_ctrl and sitl_plant import neither each other nor mission.

offboard_ctrl will be pointed at real PX4/ArduPilot vehicles, so it must run without the plant; the plant
must not know the controller. Checked statically (every module's AST, including imports inside functions)
and dynamically (a fresh interpreter importing the controller process and CLI loads no forbidden module).
"""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FORBIDDEN = {"offboard_ctrl": {"sitl_plant", "mission"}, "sitl_plant": {"offboard_ctrl", "mission"},
             "vehicle_interface": {"sitl_plant", "offboard_ctrl", "mission"}}   # shared: imports neither side


def imported_top_level_names(source: str, depth: int = 0, filename: str = "<module>"):
    """(line, top-level package name) of every import anywhere in a module's source, including imports in
    functions and importlib.import_module / __import__ with a literal name. Relative imports stay in the
    module's own package unless they climb above it (depth: the module's sub-package depth), reported '..'."""
    tree = ast.parse(source, filename=filename)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.lineno, (node.module or "").split(".")[0]
            elif node.level - 1 > depth:
                yield node.lineno, ".."
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module", "__import__"):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                yield node.lineno, node.args[0].value.split(".")[0]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_stay_in_their_lane(package):
    modules = sorted((REPO / package).rglob("*.py"))
    assert modules, f"no modules found in {package}"
    bad = []
    for path in modules:
        depth = len(path.relative_to(REPO / package).parts) - 1
        for lineno, name in imported_top_level_names(path.read_text(), depth, str(path)):
            if name in FORBIDDEN[package] or name == "..":
                bad.append(f"{path.relative_to(REPO)}:{lineno} imports {name}")
    assert not bad, "\n".join(bad)


def test_checker_catches_forbidden_imports():
    """The AST walk sees nested, aliased, dotted, relative-escaping and dynamic imports (so the test above
    can fail)."""
    src = ("def f():\n    import sitl_plant.plant as p\n"
           "from mission import inprocess\n"
           "from .. import other_package\n"
           "import importlib\nimportlib.import_module('offboard_ctrl.links')\n")
    names = {n for _, n in imported_top_level_names(src)}
    assert {"sitl_plant", "mission", "offboard_ctrl", ".."} <= names
    assert {n for _, n in imported_top_level_names("from . import codec\nfrom .links import X\n")} == set()


def test_controller_process_loads_no_plant_or_mission_module():
    code = ("import sys, offboard_ctrl.process, offboard_ctrl.cli\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('sitl_plant', 'mission'))\n"
            "print(','.join(bad))\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], cwd=str(REPO), env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"loaded: {out.stdout.strip()}"
