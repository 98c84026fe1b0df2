"""The workspace's package ladder: every import of a package's code points down, never up or sideways.

model/bag → ros → the four node packages (controller, sim, estimator, reference: none imports another) →
flight (schema and recording) → bringup (composition) and analysis (pure: never flies) → experiments.
The imports are read from the source (``ast``, module level and inside functions alike), so a lazy
import cannot hide an arrow that points the wrong way. Tests are not package code and may reach up.

And: a project module imported inside a function is the exception, not a habit — each such import says
why on its own line (a trailing comment), e.g. an optional heavy dependency.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2]

RUNG = {
    "ea_model": 0, "ea_bag": 0,
    "ea_ros": 1,
    "ea_controller": 2, "ea_sim": 2, "ea_estimator": 2, "ea_reference": 2,
    "ea_flight": 3,
    "ea_bringup": 4, "ea_analysis": 4,
    "ea_experiments": 5,
}
"""The ladder: a package may import only packages on a lower rung."""

NODE_PACKAGES = ("ea_controller", "ea_sim", "ea_estimator", "ea_reference")


def package_modules(package: str) -> Iterator[Path]:
    yield from sorted((SRC / package / package).rglob("*.py"))


def imports(path: Path) -> Iterator[tuple[int, str, bool, str]]:
    """(line, imported top-level package, inside a function, source line) of every import in ``path``."""
    source = path.read_text()
    lines = source.splitlines()
    tree = ast.parse(source)
    inside: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for child in ast.walk(node):
                if isinstance(child, ast.Import | ast.ImportFrom):
                    inside.add(id(child))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        else:
            continue
        for name in names:
            yield node.lineno, name.partition(".")[0], id(node) in inside, lines[node.lineno - 1]


def test_every_package_is_on_the_ladder() -> None:
    found = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").is_file())
    assert found == sorted(RUNG), f"packages {found} vs ladder {sorted(RUNG)}: place new packages on a rung"


@pytest.mark.parametrize("package", sorted(RUNG))
def test_imports_point_down_the_ladder(package: str) -> None:
    wrong = []
    for path in package_modules(package):
        for line, target, _inside, _text in imports(path):
            if target in RUNG and target != package and RUNG[target] >= RUNG[package]:
                wrong.append(f"{path.relative_to(SRC)}:{line}: {package} (rung {RUNG[package]}) imports {target} "
                             f"(rung {RUNG[target]})")
    assert not wrong, "imports that point up or sideways:\n" + "\n".join(wrong)


def test_no_node_package_imports_another() -> None:
    wrong = [f"{path.relative_to(SRC)}:{line}: imports {target}"
             for package in NODE_PACKAGES for path in package_modules(package)
             for line, target, _inside, _text in imports(path) if target in NODE_PACKAGES and target != package]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("package", sorted(RUNG))
def test_imports_inside_functions_say_why(package: str) -> None:
    silent = [f"{path.relative_to(SRC)}:{line}: {text.strip()}"
              for path in package_modules(package)
              for line, _target, inside, text in imports(path) if inside and "#" not in text]
    assert not silent, ("imports inside functions without a reason (move them to the top, or say why on the line, "
                        "e.g. '# optional heavy dependency'):\n" + "\n".join(silent))
