"""The README's layout table, generated from the source tree (ROS-free, standard library only).

One row per ament_python package ``ros2_ws/src/ea_*`` (a directory with a ``package.xml``), in name order:

* ``modules``: the ``.py`` files of the package's module directory ``ea_x/ea_x/`` (sub-packages included);
* ``code lines``: their non-blank, non-comment lines (a line whose first non-space character is ``#`` is a
  comment; docstrings count as code), with each package's share of the total;
* ``test lines``: the same over every ``.py`` file under ``ea_x/test/`` (tests, conftest, fixtures, benchmarks);
* ``test functions``: the ``def test_...`` (and ``async def test_...``) definitions in them, each counted once
  however it is parametrized;
* ``imports (ea_*)``: the other ``ea_*`` packages the modules import (absolute ``import`` / ``from`` statements,
  read with :mod:`ast`), or ``—``.

:func:`layout_table` writes the Markdown table; :func:`readme_table` and :func:`replace_readme_table` find and
replace it in the README text (scripts/layout_table.py is the command line, ea_analysis/test checks the README).
:func:`undeclared_imports` lists the imports a package's ``package.xml`` does not declare.
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

HEADER = ("| package | modules | code lines | test lines | test functions | imports (ea_*) |\n"
          "|---|---:|---:|---:|---:|---|")
_TEST_FUNCTION = re.compile(r"^\s*(?:async\s+)?def\s+test_", re.MULTILINE)
#: package.xml tags that declare a dependency the installed package needs at run time.
_RUN_DEPENDS = ("depend", "exec_depend")


@dataclass(frozen=True)
class PackageLayout:
    """One row of the layout table."""

    name: str
    modules: int
    code_lines: int
    test_lines: int
    test_functions: int
    imports: tuple[str, ...]


def counted_lines(text: str) -> int:
    """Non-blank lines whose first non-space character is not ``#``."""
    return sum(1 for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#"))


def imported_packages(source: str) -> set[str]:
    """Top-level names of the absolute imports of a module's source."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def packages(src: Path) -> list[Path]:
    """The package directories under ``src`` (``ea_*`` with a package.xml), in name order."""
    return sorted(p for p in Path(src).glob("ea_*") if (p / "package.xml").is_file())


def package_layout(package: Path) -> PackageLayout:
    """The row of one package directory (``ros2_ws/src/ea_x``)."""
    modules = sorted((package / package.name).rglob("*.py"))
    tests = sorted((package / "test").rglob("*.py"))
    sources = [m.read_text(encoding="utf-8") for m in modules]
    test_sources = [t.read_text(encoding="utf-8") for t in tests]
    imports = set().union(*(imported_packages(s) for s in sources)) if sources else set()
    return PackageLayout(
        name=package.name,
        modules=len(modules),
        code_lines=sum(counted_lines(s) for s in sources),
        test_lines=sum(counted_lines(s) for s in test_sources),
        test_functions=sum(len(_TEST_FUNCTION.findall(s)) for s in test_sources),
        imports=tuple(sorted(name for name in imports if name.startswith("ea_") and name != package.name)),
    )


def layout_rows(src: Path) -> list[PackageLayout]:
    """Every package's row (see the module docstring)."""
    return [package_layout(p) for p in packages(src)]


def layout_table(src: Path) -> str:
    """The Markdown table of :func:`layout_rows` (no trailing newline)."""
    rows = layout_rows(src)
    total = sum(r.code_lines for r in rows) or 1
    lines = [HEADER]
    for r in rows:
        share = round(100.0 * r.code_lines / total)
        lines.append(f"| `{r.name}` | {r.modules} | {r.code_lines:,} ({share} %) | {r.test_lines:,} | "
                     f"{r.test_functions} | {', '.join(r.imports) or '—'} |")
    return "\n".join(lines)


def _table_span(text: str) -> tuple[int, int]:
    """(start, end) offsets of the layout table in a README text; ValueError if it has none."""
    start = text.find(HEADER.splitlines()[0])
    if start < 0:
        raise ValueError(f"no layout table (a line {HEADER.splitlines()[0]!r}) in the README")
    end = start
    for line in text[start:].splitlines(keepends=True):
        if not line.startswith("|"):
            break
        end += len(line)
    return start, end


def readme_table(text: str) -> str:
    """The layout table as the README shows it (no trailing newline)."""
    start, end = _table_span(text)
    return text[start:end].rstrip("\n")


def replace_readme_table(text: str, table: str) -> str:
    """The README text with its layout table replaced by ``table``."""
    start, end = _table_span(text)
    return text[:start] + table + "\n" + text[end:]


def undeclared_imports(src: Path) -> dict[str, list[str]]:
    """{package: the ea_* packages its modules import that its package.xml does not declare} (non-empty only)."""
    out: dict[str, list[str]] = {}
    for package in packages(src):
        root = ElementTree.parse(package / "package.xml").getroot()
        declared = {(element.text or "").strip() for tag in _RUN_DEPENDS for element in root.iter(tag)}
        missing = [name for name in package_layout(package).imports if name not in declared]
        if missing:
            out[package.name] = missing
    return out


__all__ = [
    "HEADER",
    "PackageLayout",
    "counted_lines",
    "imported_packages",
    "layout_rows",
    "layout_table",
    "package_layout",
    "packages",
    "readme_table",
    "replace_readme_table",
    "undeclared_imports",
]
