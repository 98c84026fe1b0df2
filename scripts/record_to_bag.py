#!/usr/bin/env python3
"""Turn a core flight's compact record (record.zip, what sweeps keep) into the rosbag2 MCAP bag of that flight.

  ./scripts/record_to_bag.py RECORD.zip OUT_BAG

RECORD.zip is a record file or the run dir holding it; OUT_BAG a new (or empty) bag directory. The bag is the
one ``./scripts/run.py --backend core`` records for the same flight (the graph's topics, schemas, payloads and
sim-clock log times; what it holds and how it differs from a graph bag: ea_bringup/flight.py): the plant and
sensors are flown again with the recorded commands and checked against the record step by step. Exit 0 with
the bag's path and message counts (JSON); 2 for a record that cannot be read or replayed, or an OUT_BAG that
exists and is not empty.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("record", type=Path, help="record.zip (or the run dir holding it)")
    parser.add_argument("out_bag", type=Path, help="the bag directory to write (must not exist or be empty)")
    args = parser.parse_args(argv)
    from ea_bag import BagError, topic_message_counts
    from ea_bringup.flight import record_to_bag
    from ea_flight.record import RECORD_FILE, FlightRecord, RecordingError
    from ea_model.config import ConfigError

    path = args.record / RECORD_FILE if args.record.is_dir() else args.record
    try:
        record = FlightRecord.load(path)
        bag = record_to_bag(record, args.out_bag)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, BagError, RecordingError, ConfigError) as err:
        print(f"record_to_bag.py: {path}: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"bag": str(bag), "message_counts": topic_message_counts(bag)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
