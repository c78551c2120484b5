"""Guard rails: imports go down the layers of the README, modules stay small, ruff is clean."""

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .test_problem_cli import ROOT

PACKAGE = ROOT / "swingfree"

#: the layers of the README, bottom first: a module imports only from layers below its own
LAYERS = (
    ("errors",),
    ("params", "fastcall", "csvio", "data", "jitcache"),
    ("kinematics",),
    ("dynamics",),
    ("stability", "hydraulics"),
    ("model",),
    ("slewing.params",),
    ("slewing.kinematics",),
    ("slewing.dynamics",),
    ("slewing.stability",),
    ("slewing.model",),
    ("slewing.rating",),
    ("slewing",),
    ("trajectories",),
    ("slewing.motion",),
    ("outputs",),
    ("machines",),
    ("engines",),
    ("simulate",),
    ("slewing.simulate",),
    ("plantmodel",),
    ("hydroplant",),
    ("metrics", "identify", "validation", "scene", "plant"),
    ("schema",),
    ("problem",),
    ("report",),
    ("plots",),
    ("plan.settings", "plan.request", "plan.stagenlp"),
    ("plan.rows",),
    ("plan.transcription", "plan.guess", "plan.library"),
    ("plan.result",),
    ("plan.verify", "plan.topp", "plan.shaping"),
    ("plan.hydroverify",),
    ("plan.ocp",),
    ("slewing.ocp",),
    ("slewing.plan", "slewing.topp"),
    ("slewing.study",),
    ("slewing.compare", "slewing.dynrating"),
    ("plan.registry",),
    ("plan",),
    ("ocp",),
    ("control.stepmodel", "control.actuators", "control.command", "control.qp"),
    ("control.linear",),
    ("control.hydrorows",),
    ("control.estimate", "control.mpc"),
    ("control.generated",),
    ("control.limiter",),
    ("control.update",),
    ("control.generated_controller",),
    ("control.controller",),
    ("control",),
    ("plan.control",),
    ("sweep",),
    ("closedloop",),
    ("control.export",),
    ("chart", "montecarlo", "paper", "study", "loopstudy"),
    ("bench",),
    ("cliargs",),
    ("cli",),
    ("__main__", "__init__"),
)
LEVEL = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" and len(rel.parts) > 1 else rel.parts
        yield ".".join(parts), path


def _imports(name: str, path: Path):
    """The swingfree modules that ``name`` imports (relative imports resolved)."""
    package = name.split(".")[:-1] if path.name != "__init__.py" else name.split(".")
    if name == "__init__":
        package = []
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1] if node.level > 1 else package
                target = [*base, *(node.module.split(".") if node.module else [])]
                if not node.module:  # from . import a, b
                    for alias in node.names:
                        yield ".".join([*target, alias.name]), node.lineno
                else:
                    yield ".".join(target), node.lineno
            elif node.module and node.module.startswith("swingfree"):
                yield node.module.removeprefix("swingfree").lstrip("."), node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("swingfree"):
                    yield alias.name.removeprefix("swingfree").lstrip("."), node.lineno


def test_every_module_has_a_layer():
    missing = [name for name, _ in _modules() if name not in LEVEL]
    assert not missing, f"add these modules to LAYERS (and the README's layout): {missing}"


def test_imports_only_go_down():
    wrong = []
    for name, path in _modules():
        for target, line in _imports(name, path):
            if target in LEVEL and LEVEL[target] >= LEVEL[name]:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {target} "
                             f"(layer {LEVEL[target]} >= {LEVEL[name]})")
    assert not wrong, "\n".join(wrong)


def test_the_layering_check_sees_an_upward_import(tmp_path):
    """The check itself: an upward import in a module is reported."""
    bad = tmp_path / "kinematics.py"
    bad.write_text("from .plan.ocp import Planner\nfrom . import model\n")
    assert [t for t, _ in _imports("kinematics", bad)] == ["plan.ocp", "model"]


def test_only_plots_imports_matplotlib():
    users = []
    for name, path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(m.startswith("matplotlib") for m in mods):
                users.append(name)
    assert set(users) == {"plots"}


def test_no_module_class_or_function_is_too_long():
    """Modules <= 500 lines, classes <= 300, functions <= 120."""
    long = []
    for _, path in _modules():
        src = path.read_text()
        if len(src.splitlines()) > 500:
            long.append(f"{path.name}: {len(src.splitlines())} lines")
        for node in ast.walk(ast.parse(src)):
            size = getattr(node, "end_lineno", 0) - getattr(node, "lineno", 0) + 1
            if isinstance(node, ast.ClassDef) and size > 300:
                long.append(f"{path.name}: class {node.name} {size} lines")
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and size > 120:
                long.append(f"{path.name}: {node.name}() {size} lines")
    assert not long, long


def test_ruff_is_clean():
    ruff = shutil.which("ruff")
    if ruff is None:  # the [test] extra installs it; without it, run it as a module
        cmd = [sys.executable, "-m", "ruff"]
    else:
        cmd = [ruff]
    run = subprocess.run([*cmd, "check", "--no-cache", "swingfree", "tests", "scripts"], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


@pytest.mark.parametrize("name", ["swingfree.ocp", "swingfree.plan"])
def test_the_readme_names_still_import(name):
    module = __import__(name, fromlist=["PlanRequest"])
    for attr in ("PlannerSettings", "PlanRequest", "planner_for", "PlanStatus", "DirectCollocation"):
        assert hasattr(module, attr)
