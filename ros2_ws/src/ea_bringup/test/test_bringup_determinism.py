"""Two graph flights with the same configuration and seed record byte-identical payloads.

Compared: the raw CDR payload of every message, per topic, in order, from the MCAP files, and their
log times (in lockstep, the stamps). Excluded: /rosout and /parameter_events, whose messages carry
wall-clock stamps. A different seed changes the /sim/ground_truth payloads. ROS_DOMAIN_IDs 193-195.
"""

from __future__ import annotations

from collections import defaultdict

from ea_bag import read_bag_once
from ea_bringup.flight import fly
from ea_flight.flight_config import flight_config

WALL_CLOCK_TOPICS = ("/rosout", "/parameter_events")
PRESET = "paper_code"
OVERRIDES = {"controller.mode": "ea"}


def _payloads(bag) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    contents = read_bag_once(bag)
    for topic, messages in contents.messages.items():
        if topic not in WALL_CLOCK_TOPICS:
            out[topic] = [data for _log, _publish, data in messages]
    return dict(out)


def _log_times(bag) -> dict[str, list[int]]:
    contents = read_bag_once(bag)
    return {topic: [log for log, _publish, _data in messages] for topic, messages in contents.messages.items()
            if topic not in WALL_CLOCK_TOPICS}


def _flight(tmp_path, name, seed, duration, domain):
    config = flight_config(PRESET, {**OVERRIDES, "seed": seed})
    return fly(config, duration, "graph", tmp_path / name, domain_id=domain).recording


def test_same_seed_same_payloads_other_seed_differs(tmp_path):
    bag_a, bag_b = _flight(tmp_path, "a", 7, 0.2, 193), _flight(tmp_path, "b", 7, 0.2, 194)
    a, b = _payloads(bag_a), _payloads(bag_b)
    assert _log_times(bag_a) == _log_times(bag_b)  # lockstep log times are the stamps: deterministic too
    assert set(a) == set(b)
    assert len(a["/sim/ground_truth"]) == 200 and len(a["/sim/applied_wrench"]) == 200
    for topic in a:
        assert len(a[topic]) == len(b[topic]), topic
        assert a[topic] == b[topic], topic
    c = _payloads(_flight(tmp_path, "c", 8, 0.05, 195))
    n = len(c["/sim/ground_truth"])
    assert n == 50
    assert all(x != y for x, y in zip(a["/sim/ground_truth"][:n], c["/sim/ground_truth"], strict=True))
