"""The README's layout table is the tree's: packages, modules, code and test lines, test functions, ea_* imports.

Like the README's commands (ea_bringup/test/test_bringup_readme_commands.py), the table is a contract: it must
equal what ea_analysis.layout_table generates from the tree now (regenerate with
``./scripts/layout_table.py --write README.md``), every import it lists must be declared in the package's
package.xml, as its caption says, and the generator itself counts a small tree built here by hand right.
"""

from __future__ import annotations

import difflib
import os
import subprocess
import sys
from pathlib import Path

from ea_analysis.layout_table import layout_table, readme_table, replace_readme_table, undeclared_imports

ROOT = Path(__file__).resolve().parents[4]
SRC = ROOT / "ros2_ws" / "src"
README = ROOT / "README.md"
REGENERATE = "./scripts/layout_table.py --write README.md"


def test_readme_layout_table_is_the_trees() -> None:
    shown, generated = readme_table(README.read_text(encoding="utf-8")), layout_table(SRC)
    diff = "\n".join(difflib.unified_diff(shown.splitlines(), generated.splitlines(), "README.md", "the tree",
                                          lineterm=""))
    assert shown == generated, f"the README's layout table is stale; regenerate it with: {REGENERATE}\n{diff}"


def test_every_listed_import_is_declared_in_package_xml() -> None:
    assert undeclared_imports(SRC) == {}


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def test_generator_counts_a_hand_made_tree(tmp_path: Path) -> None:
    """Two packages with known contents: every number of the table counted by hand."""
    src = tmp_path / "src"
    package_xml = "<package><name>{0}</name><exec_depend>{1}</exec_depend></package>\n"
    _write(src / "ea_alpha" / "package.xml", package_xml.format("ea_alpha", "ea_beta"))
    _write(src / "ea_alpha" / "ea_alpha" / "__init__.py", '"""Alpha."""\n')  # 1 line
    _write(src / "ea_alpha" / "ea_alpha" / "core.py",  # 6 lines: blank and comment lines do not count
           "# a comment\nimport numpy as np\nfrom ea_beta.x import y\n\n    # indented comment\n"
           "import ea_gamma.sub\nfrom . import core\nfrom ea_alpha import z\nvalue = '#not a comment'\n")
    _write(src / "ea_alpha" / "ea_alpha" / "sub" / "deep.py", "x = 1\n")  # a sub-package module: 1 line
    _write(src / "ea_alpha" / "test" / "test_a.py",  # 7 lines, 3 test functions (a method and an async one)
           "def test_one():\n    pass\n\nclass TestX:\n    def test_two(self):\n        pass\n"
           "async def test_three():\n    pass\n")
    _write(src / "ea_alpha" / "test" / "fixtures" / "make.py", "def helper():\n    return 1\n")  # 2 lines
    _write(src / "ea_beta" / "package.xml", package_xml.format("ea_beta", "python3-numpy"))
    _write(src / "ea_beta" / "ea_beta" / "x.py", "\n".join(f"y{i} = {i}" for i in range(13)) + "\n")  # 13 lines
    _write(src / "ea_nothing" / "notes.txt", "a directory without package.xml is not a package\n")
    assert layout_table(src) == (
        "| package | modules | code lines | test lines | test functions | imports (ea_*) |\n"
        "|---|---:|---:|---:|---:|---|\n"
        "| `ea_alpha` | 3 | 8 (38 %) | 9 | 3 | ea_beta, ea_gamma |\n"  # 8 of 21 code lines
        "| `ea_beta` | 1 | 13 (62 %) | 0 | 0 | — |")
    assert undeclared_imports(src) == {"ea_alpha": ["ea_gamma"]}
    readme = ("# Title\n\ntext\n\n| package | modules | code lines | test lines | test functions | imports (ea_*) |\n"
              "|---|---:|---:|---:|---:|---|\n| `ea_x` | 1 | 1 (100 %) | 0 | 0 | — |\n\nafter\n")
    replaced = replace_readme_table(readme, layout_table(src))
    assert readme_table(replaced) == layout_table(src)
    assert replaced.startswith("# Title\n\ntext\n\n| package | modules | code lines") and replaced.endswith(
        "| — |\n\nafter\n")


def test_layout_table_script_checks_and_prints(tmp_path: Path) -> None:
    """scripts/layout_table.py: the table on stdout; --check exits 1 with the command to regenerate on a stale
    copy of the README, 0 once --write has rewritten it."""
    env = dict(os.environ, EA_BOOTSTRAPPED="1")
    script = [sys.executable, str(ROOT / "scripts" / "layout_table.py")]
    printed = subprocess.run(script, env=env, capture_output=True, text=True, timeout=60)
    assert printed.returncode == 0, printed.stderr
    assert printed.stdout.rstrip("\n") == layout_table(SRC)
    stale = tmp_path / "README.md"
    stale.write_text(README.read_text(encoding="utf-8").replace("| `ea_bag` | ", "| `ea_bag` | 999"),
                     encoding="utf-8")
    checked = subprocess.run([*script, "--check", str(stale)], env=env, capture_output=True, text=True, timeout=60)
    assert checked.returncode == 1 and f"./scripts/layout_table.py --write {stale}" in checked.stderr
    written = subprocess.run([*script, "--write", str(stale)], env=env, capture_output=True, text=True, timeout=60)
    assert written.returncode == 0, written.stderr
    again = subprocess.run([*script, "--check", str(stale)], env=env, capture_output=True, text=True, timeout=60)
    assert again.returncode == 0, again.stdout
    assert readme_table(stale.read_text(encoding="utf-8")) == layout_table(SRC)
