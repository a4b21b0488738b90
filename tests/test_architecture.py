"""Import layering as docs/ARCHITECTURE.md states it ("Module map: layers").

The layer table is read from the document itself, so the page and the code cannot drift
apart: every module of the installed packages (``pushwiper``, ``pushwiper.executors``,
``pushwiper.baselines``, mapped from their folders by ``pyproject.toml``) must be listed
once, and every ``import`` / ``from ... import`` of a project module, parsed with ``ast``
(inside functions and under ``TYPE_CHECKING`` included), must point to the same layer or
a lower one.  A separate check finds import cycles.
"""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"
FACADE = "pushwiper"  # the public facade re-exports lazily; it stands outside the layers


def _modules() -> dict[str, Path]:
    """Dotted name -> file, for every module of the packages ``pyproject.toml`` maps."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = tool["package-dir"]
    out: dict[str, Path] = {}
    for package in tool["packages"]:
        top = max((p for p in dirs if package == p or package.startswith(p + ".")), key=len)
        rest = package[len(top) :].lstrip(".")
        folder = ROOT / dirs[top] / rest.replace(".", "/")
        for f in folder.glob("*.py"):
            out[package if f.stem == "__init__" else f"{package}.{f.stem}"] = f
    return out


MODULES = _modules()


def _layers() -> list[tuple[int, str, list[str]]]:
    text = ARCHITECTURE.read_text()
    m = re.search(r"<!-- layers:[^>]*-->\s*```text\n(.*?)```", text, re.S)
    assert m, "docs/ARCHITECTURE.md lost its layer block (<!-- layers: ... --> + ```text)"
    rows = []
    for line in m.group(1).strip().splitlines():
        number, name, *patterns = line.split()
        rows.append((int(number), name, patterns))
    return rows


LAYERS = _layers()


def _matches(module: str, pattern: str) -> bool:
    name = f"pushwiper.{pattern}"
    if name.endswith(".*"):
        package = name[:-2]
        return module == package or module.startswith(package + ".")
    return module == name


def _layer_of(module: str) -> int:
    hits = [n for n, _, pats in LAYERS for p in pats if _matches(module, p)]
    assert len(hits) == 1, f"{module} is listed {len(hits)} times in the layer table"
    return hits[0]


def _resolve(name: str) -> str | None:
    """The project module an imported dotted name lives in (None: not a project module)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str) -> set[str]:
    """Project modules ``module`` imports anywhere in its file."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package
                for _ in range(node.level - 1):
                    parent = parent.rpartition(".")[0]
                base = f"{parent}.{base}" if base else parent
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]
            # ``from pkg import submodule`` depends on the submodule, not on the package
            names = subs if len(subs) == len(node.names) else [base, *subs]
        else:
            continue
        for name in names:
            target = _resolve(name) if name.startswith("pushwiper") else None
            if target is not None and target not in (module, FACADE):
                out.add(target)
    return out


GRAPH = {m: _imports(m) for m in MODULES if m != FACADE}


def test_the_layer_table_lists_every_module_once_and_nothing_else():
    unlisted = [
        m
        for m in MODULES
        if m != FACADE and not any(_matches(m, p) for _, _, pats in LAYERS for p in pats)
    ]
    assert not unlisted, f"add these modules to the layer table in ARCHITECTURE.md: {unlisted}"
    for module in GRAPH:
        _layer_of(module)  # exactly once
    stale = [p for _, _, pats in LAYERS for p in pats if not any(_matches(m, p) for m in MODULES)]
    assert not stale, f"the layer table names modules that do not exist: {stale}"
    assert [n for n, _, _ in LAYERS] == list(range(len(LAYERS)))


def test_no_module_imports_a_higher_layer():
    upward = [
        f"{m} (layer {_layer_of(m)}) imports {d} (layer {_layer_of(d)})"
        for m, deps in sorted(GRAPH.items())
        for d in sorted(deps)
        if _layer_of(d) > _layer_of(m)
    ]
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_no_import_cycles():
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(GRAPH[m]):
            if state.get(d) == 1:
                cycle = [*stack[stack.index(d) :], d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_the_checker_sees_an_upward_import(tmp_path):
    """The parser catches the imports it must: absolute, relative, lazy, TYPE_CHECKING."""
    src = tmp_path / "probe.py"
    src.write_text(
        "from typing import TYPE_CHECKING\n"
        "from . import runner\n"
        "if TYPE_CHECKING:\n"
        "    from pushwiper.executors.sim import SimExecutor\n"
        "def f():\n"
        "    import pushwiper.evaluation\n"
    )
    MODULES["pushwiper.probe"] = src
    try:
        found = _imports("pushwiper.probe")
    finally:
        del MODULES["pushwiper.probe"]
    assert found == {"pushwiper.runner", "pushwiper.executors.sim", "pushwiper.evaluation"}


def _reachable(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for d in GRAPH.get(todo.pop(), ()):
            if d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


@pytest.mark.parametrize(
    "module",
    [
        "pushwiper.policy.planner",
        "pushwiper.policy.dataset",
        "pushwiper.policy.train",
        "pushwiper.policy.augment",
        "pushwiper.policy.capture_augment",
        "pushwiper.stop_rule",
        "pushwiper.objective",
        "pushwiper.maskops",
    ],
)
def test_the_mask_path_of_plan_stroke_never_enters_the_demonstrator(module):
    """The policy, the stop rule and the mask geometry do not import the scripted
    expert, directly or through anything they import (issue 15, acceptance)."""
    assert "pushwiper.expert" not in _reachable(module) | {module}


#: Lines above which a module must say at its top why it stays one module.
LONG_MODULE_LINES = 600


@pytest.mark.parametrize(
    "name",
    sorted(n for n, f in MODULES.items() if len(f.read_text().splitlines()) > LONG_MODULE_LINES),
)
def test_a_long_module_says_why_it_stays_one(name):
    text = MODULES[name].read_text()
    doc = ast.get_docstring(ast.parse(text)) or ""
    m = re.search(r"Length \(~([\d,]+) lines\), one module:", doc)
    assert m, (
        f"{name} has over {LONG_MODULE_LINES} lines and no 'Length (~N lines), one module: "
        "<reason>' paragraph in its docstring"
    )
    # the figure is kept true (within 10 %), wherever the docstring states it
    n = len(text.splitlines())
    for said in re.findall(r"Length \(~([\d,]+) lines\)", doc):
        assert abs(int(said.replace(",", "")) - n) <= 0.1 * n, (
            f"{name} says ~{said} lines but has {n}: update its 'Length (~N lines)' note"
        )
