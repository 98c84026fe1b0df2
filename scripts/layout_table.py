#!/usr/bin/env python3
"""Print the README's layout table (packages, modules, code and test lines, test functions, ea_* imports),
generated from the source tree by ea_analysis.layout_table; --check / --write compare it with or write it into
a README.

  ./scripts/layout_table.py                    # print the table
  ./scripts/layout_table.py --check README.md  # exit 1 (with a diff) when the README's table is stale
  ./scripts/layout_table.py --write README.md  # replace the README's table with the generated one

Exit codes: 0 printed / up to date / written; 1 stale (--check); 2 no table in that file.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

from ea_analysis.layout_table import layout_table, readme_table, replace_readme_table  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str]) -> int:
    """Print, check or write the layout table (see the module docstring); the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    action = parser.add_mutually_exclusive_group()
    action.add_argument("--check", type=Path, metavar="README", help="compare with the table in this file")
    action.add_argument("--write", type=Path, metavar="README", help="replace the table in this file")
    parser.add_argument("--src", type=Path, default=ROOT / "ros2_ws" / "src", help="the packages' directory")
    args = parser.parse_args(argv)
    table = layout_table(args.src)
    path = args.check or args.write
    if path is None:
        print(table)
        return 0
    text = path.read_text(encoding="utf-8")
    try:
        shown = readme_table(text)
    except ValueError as err:
        print(f"layout_table.py: {path}: {err}", file=sys.stderr)
        return 2
    if args.write:
        if shown != table:
            path.write_text(replace_readme_table(text, table), encoding="utf-8")
        print(f"layout_table.py: {path}: {'table rewritten' if shown != table else 'table up to date'}")
        return 0
    if shown == table:
        return 0
    diff = difflib.unified_diff(shown.splitlines(), table.splitlines(), f"{path} (shown)", "the tree", lineterm="")
    print("\n".join(diff))
    print(f"layout_table.py: {path}: the layout table is stale; regenerate it with: "
          f"./scripts/layout_table.py --write {path}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
