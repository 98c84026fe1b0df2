#!/usr/bin/env python3
"""Make a bag whose recorder died (SIGKILL, power loss, disk full) whole again.

RUN_OR_BAG is a run dir (containing bag/) or a bag dir. The MCAP file is read record by record
(CRC-checked) up to the last complete chunk and rewritten as a complete file with summary and
footer; metadata.yaml is regenerated from what was recovered (ea_bag.recover_bag). The
original file is kept beside it as <name>.mcap.orig. Prints the recovered messages per topic
(--json: as JSON). Repairing an intact bag rewrites the same content. A bag that is complete (its
MCAP summary is there) but damaged inside (a corrupt chunk, counts that disagree with its summary) is
refused and left as it is: recovery keeps only the records before the first damaged one, so it would
silently drop the rest of a flight whose recorder did finish.

Exit codes: 0 repaired; 2 not a bag / cannot be recovered / complete but damaged.

Example:  ./scripts/repair.py runs/20260101_120000_ea
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()


def resolve_bag_dir(path: Path) -> Path:
    """``path`` itself if it is a bag dir (has *.mcap), else ``path/bag``; NotABagError otherwise."""
    for candidate in (path, path / "bag"):
        if candidate.is_dir() and any(candidate.glob("*.mcap")):
            return candidate
    raise NotABagError(f"{path}: not a bag (no *.mcap in it nor in {path / 'bag'})")


class NotABagError(ValueError):
    """The path holds no bag."""


def main(argv: list[str]) -> int:
    import argparse
    import json

    from ea_bag import BagError, bag_is_complete, read_bag_once, recover_bag

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, metavar="RUN_OR_BAG", help="run dir (with bag/) or bag dir")
    parser.add_argument("--json", action="store_true", help="print the recovered counts as JSON")
    args = parser.parse_args(argv)
    try:
        bag_dir = resolve_bag_dir(args.path)
        try:
            was_complete = bag_is_complete(bag_dir)
        except BagError:
            was_complete = False
        if was_complete:
            try:
                read_bag_once(bag_dir)  # every chunk, CRC-checked, against the summary's counts
            except BagError as err:
                raise BagError(f"{bag_dir}: the bag is complete (its recorder closed it) but damaged: {err}; "
                               "recovery would keep only the records before the damage, so nothing was "
                               "changed") from err
        counts = recover_bag(bag_dir)
    except (NotABagError, BagError, OSError) as err:
        print(f"repair.py: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"bag": str(bag_dir), "was_complete": was_complete, "message_counts": counts}, indent=2))
        return 0
    print(f"repair.py: {bag_dir}: {'was already complete; rewritten' if was_complete else 'repaired'}; "
          f"metadata.yaml rewritten; {sum(counts.values())} messages recovered")
    print(f"{'topic':32s} messages")
    for topic, n in sorted(counts.items()):
        print(f"{topic:32s} {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
