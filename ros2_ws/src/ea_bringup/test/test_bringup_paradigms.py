"""Every filter, control law and awareness kind through the real node graph: graph ≡ ROS-free core (max |Δ| 0.0 on
every recorded array), and the same seed twice gives identical bag payloads.

The kinds are combined so that three short flights cover them all: ukf with the geometric law and parametric
awareness, iekf with INDI and the additive term, the EKF with disturbance states and geometric-additive. Domains
196-198, LOCALHOST discovery (scripts/env.sh); run_graph stops every child by PID.
"""

from __future__ import annotations

import pytest
from ea_bag import read_bag_once
from ea_bringup.flight import fly, with_duration
from ea_flight.flight_config import flight_config
from test_bringup_graph import _check_against_core

DURATION = 0.3
COMBINATIONS = [
    ({"estimator.kind": "ukf", "controller.law": "geometric", "controller.awareness": "parametric"}, 196),
    ({"estimator.kind": "iekf", "controller.law": "indi", "controller.awareness": "additive"}, 197),
    ({"estimator.disturbance_states": True, "controller.law": "geometric", "controller.awareness": "additive"}, 198),
]


@pytest.mark.parametrize(("overrides", "domain_id"), COMBINATIONS,
                         ids=["ukf-geometric-parametric", "iekf-indi-additive", "ekf_disturbance-geometric-additive"])
def test_every_kind_flies_the_graph_exactly_like_the_core(tmp_path, overrides, domain_id):
    config = flight_config("paper_text", {"controller.mode": "ea", **overrides})
    first = fly(config, DURATION, "graph", tmp_path / "first", domain_id=domain_id)
    assert _check_against_core(first.recording, with_duration(config, DURATION)) == 0.0
    again = fly(config, DURATION, "graph", tmp_path / "again", domain_id=domain_id)
    topics = ("/odom", "/cmd", "/controller/diagnostics")
    a, b = read_bag_once(first.recording, topics), read_bag_once(again.recording, topics)
    for topic in topics:
        assert [m[2] for m in a.messages[topic]] == [m[2] for m in b.messages[topic]], topic
