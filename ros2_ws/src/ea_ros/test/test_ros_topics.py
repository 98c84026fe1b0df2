"""The topics table (ea_ros.topics) against the running graph: what ``expected_subscribers`` says each
publisher must see matched is what the nodes actually subscribe.

A probe node (in a thread of this process, on the graph's ROS_DOMAIN_ID, LOCALHOST discovery) counts
the subscriptions of every graph topic while a real graph runs (``count_subscribers``: every
subscription in the graph, rclpy's use_sim_time /clock subscriptions included) and keeps the largest
count seen. Graphs: the full flight (1 s, ROS_DOMAIN_ID 185), one whose controller also subscribes
its optional inputs (imu for a sensor-based ẋ, the ground truth to fly on the truth; 185 again) and
a replay of the first (estimator, recorder, replay; ROS_DOMAIN_ID 186).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from ea_bringup.flight import fly
from ea_bringup.graph import ALL_ROLES
from ea_flight.flight_config import flight_config
from ea_ros.topics import (
    CLOCK,
    GROUND_TRUTH,
    IMU,
    ODOM,
    SIM_TIME_ROLES,
    TOPICS,
    Role,
    Topic,
    controller_inputs,
    expected_subscribers,
    published_by,
    resolve,
)

ROOT = Path(__file__).resolve().parents[4]
FLIGHT_DOMAIN, REPLAY_DOMAIN = 185, 186
REPLAY_ROLES = (Role.ESTIMATOR, Role.RECORDER, Role.REPLAY)
GRAPH_TOPICS = tuple(t.name for t in TOPICS if t.publisher is not None)


class SubscriptionProbe:
    """Largest subscription count seen per topic on a domain, polled every 20 ms in a thread."""

    def __init__(self, domain_id: int, topics: tuple[str, ...]) -> None:
        self.domain_id = domain_id
        self.topics = topics
        self.largest = dict.fromkeys(topics, 0)
        self._stop = threading.Event()
        self._context: Any = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> SubscriptionProbe:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self._context = rclpy.Context()
        rclpy.init(context=self._context, domain_id=self.domain_id)
        node = rclpy.create_node("ea_test_probe", context=self._context, start_parameter_services=False)

        def poll() -> None:
            while not self._stop.is_set():
                for name in self.topics:
                    self.largest[name] = max(self.largest[name], node.count_subscribers(resolve(name)))
                time.sleep(0.02)
            node.destroy_node()

        self._thread = threading.Thread(target=poll, daemon=True)
        self._thread.start()
        time.sleep(0.5)  # the probe's own discovery before the graph starts
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        assert self._thread is not None
        self._thread.join(timeout=10)
        self._context.try_shutdown()


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, int]]]:
    out = tmp_path_factory.mktemp("topics") / "flight"
    with SubscriptionProbe(FLIGHT_DOMAIN, GRAPH_TOPICS) as probe:
        # 4 s, not less: the replay of it must live long enough for the probe's own discovery to see its
        # subscriptions (a 0.3 s replay was missed once in a loaded CI run: odom 1 of 2; since start-up got
        # faster a 1 s replay runs ~150 ms with every subscription matched, and the probe missed it too)
        result = fly(flight_config("paper_text", {"controller.mode": "ea"}), 4.0, "graph", out,
                     domain_id=FLIGHT_DOMAIN)
    assert result.recording is not None
    yield result.recording, dict(probe.largest)


@pytest.fixture(scope="module")
def replay_counts(flight: tuple[Path, dict[str, int]], tmp_path_factory: pytest.TempPathFactory) -> dict[str, int]:
    bag, _ = flight
    out = tmp_path_factory.mktemp("topics") / "replay"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(REPLAY_DOMAIN),
               EA_BOOTSTRAPPED="1")
    with SubscriptionProbe(REPLAY_DOMAIN, GRAPH_TOPICS) as probe:
        result = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), str(bag), "--domain-id",
                                 str(REPLAY_DOMAIN), "--out", str(out)], env=env, capture_output=True, text=True,
                                timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return dict(probe.largest)


def _expected_per_topic(roles: tuple[Role, ...], extra: dict[Role, tuple[Topic, ...]] | None = None) -> dict[str, int]:
    out: dict[str, int] = {}
    for counts in expected_subscribers(roles, extra).values():
        for topic, n in counts.items():
            assert topic not in out, f"{topic}: two publishers in the table"
            out[topic] = n
    return out


def test_table_is_consistent() -> None:
    """Every graph topic has one publisher role; the sim-time roles count the rclpy /clock subscription."""
    full = _expected_per_topic(ALL_ROLES)
    assert set(full) == {t.name for role in ALL_ROLES for t in published_by(role)}
    assert full[CLOCK.name] == len(CLOCK.subscribers) + len(SIM_TIME_ROLES)
    assert all(n > 0 for n in full.values()), full  # in a flight every topic has a reader (at least the recorder)


def test_full_graph_subscriptions_match_the_table(flight: tuple[Path, dict[str, int]]) -> None:
    _, seen = flight
    expected = _expected_per_topic(ALL_ROLES)
    assert {t: seen[t] for t in expected} == expected


def test_full_graph_with_optional_controller_inputs(tmp_path: Path) -> None:
    overrides = {"controller.mode": "ea", "controller.xdot_source": "sensor", "controller.state_source": "truth"}
    with SubscriptionProbe(FLIGHT_DOMAIN, GRAPH_TOPICS) as probe:
        fly(flight_config("paper_text", overrides), 0.3, "graph", tmp_path / "flight", domain_id=FLIGHT_DOMAIN)
    extra = {Role.CONTROLLER: controller_inputs(True, True)}
    expected = _expected_per_topic(ALL_ROLES, extra)
    plain = _expected_per_topic(ALL_ROLES)
    assert (expected[IMU.name], expected[GROUND_TRUTH.name]) == (plain[IMU.name] + 1, plain[GROUND_TRUTH.name] + 1)
    assert {t: probe.largest[t] for t in expected} == expected


def test_replay_graph_subscriptions_match_the_table(replay_counts: dict[str, int]) -> None:
    expected = _expected_per_topic(REPLAY_ROLES)
    assert set(expected[t] for t in ("imu", "position", "velocity", "cmd", "sim/step")) == {2}
    others = {t: n for t, n in expected.items() if t != ODOM.name}
    assert {t: replay_counts[t] for t in others} == others


def test_replay_graph_odom_subscribers_match_the_table(replay_counts: dict[str, int]) -> None:
    assert replay_counts[ODOM.name] == _expected_per_topic(REPLAY_ROLES)[ODOM.name]
