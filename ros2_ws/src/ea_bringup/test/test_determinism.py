"""Two graph flights with the same configuration and seed record byte-identical payloads.

Compared: the raw CDR payload of every message, per topic, in order, from the MCAP files (log
times differ and are not compared). Excluded: /rosout and /parameter_events, whose messages carry
wall-clock stamps. A different seed changes the /sim/ground_truth payloads. ROS_DOMAIN_IDs 193-195.
"""

from __future__ import annotations

from collections import defaultdict

from ea_bringup.graph import run_graph
from ea_bringup.graph_record import raw_messages

WALL_CLOCK_TOPICS = ("/rosout", "/parameter_events")
PRESET = "paper_code"
OVERRIDES = {"controller.mode": "ea"}


def _payloads(bag) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    for topic, data in raw_messages(bag):
        if topic not in WALL_CLOCK_TOPICS:
            out[topic].append(data)
    return dict(out)


def test_same_seed_same_payloads_other_seed_differs(tmp_path):
    a = _payloads(run_graph(PRESET, {**OVERRIDES, "seed": 7}, 0.2, tmp_path / "a", 193))
    b = _payloads(run_graph(PRESET, {**OVERRIDES, "seed": 7}, 0.2, tmp_path / "b", 194))
    assert set(a) == set(b)
    assert len(a["/sim/ground_truth"]) == 200 and len(a["/sim/applied_wrench"]) == 200
    for topic in a:
        assert len(a[topic]) == len(b[topic]), topic
        assert a[topic] == b[topic], topic
    c = _payloads(run_graph(PRESET, {**OVERRIDES, "seed": 8}, 0.05, tmp_path / "c", 195))
    n = len(c["/sim/ground_truth"])
    assert n == 50
    assert all(x != y for x, y in zip(a["/sim/ground_truth"][:n], c["/sim/ground_truth"], strict=True))
