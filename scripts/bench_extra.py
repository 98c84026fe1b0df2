#!/usr/bin/env python3
"""Speed figures that used to be printed by tests (which assert, never time): bag writing/reading and the
cost the Foxglove bridge adds to a publisher. Asserts nothing; prints JSON.

* :func:`bag_figures`: ea_bag's BagWriter and reader on nav_msgs/Odometry (from ea_bag/test/test_bag_format.py):
  CDR size, file bytes per message (zstd chunks), write rate from rclpy objects and from CDR bytes, and
  read + decode rate (mcap-ros2-support objects).
* :func:`foxglove_figures`: mean wall time of one ``publish()`` of a prebuilt Odometry (RELIABLE KEEP_ALL, no
  other subscriber) without the bridge (before and after), with the bridge and a connected client that
  watches nothing (the bridge reads nothing), and with the bridge reading for a client that watches but has
  stalled (from ea_bringup/test/test_foxglove_bridge.py); each as a ratio to the mean of the no-bridge figures.
* :func:`extra_figures`: both, plus the load average (scripts/bench.py calls it).

  ./scripts/bench_extra.py [--domain-id N] [--port P]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

T0_NS = 1_700_000_000_000_000_000  # stamps of the bag figures: ns since the epoch
STEP_NS = 4_000_000
FOXGLOVE_SUBPROTOCOL = "foxglove.sdk.v1"


def _odometry(i: int) -> Any:
    """A distinct nav_msgs/Odometry per i (every covariance entry set, as the estimator's are)."""
    from builtin_interfaces.msg import Time
    from nav_msgs.msg import Odometry

    msg = Odometry()
    ns = T0_NS + i * STEP_NS
    msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 0.1 * i, -0.2 * i, 1.0 + 0.01 * i
    msg.pose.pose.orientation.w = 1.0
    msg.pose.covariance = [float(k + i) for k in range(36)]
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = 0.5 + i, -0.25 * i
    msg.twist.covariance = [float(-k) for k in range(36)]
    return msg


def bag_figures(n: int = 5000) -> dict[str, float]:
    """BagWriter / read_bag figures on ``n`` distinct Odometry messages (see the module docstring)."""
    from ea_bag import BagWriter, canonical_cdr, read_bag
    from rclpy.serialization import serialize_message

    messages = [_odometry(i) for i in range(n)]
    payloads = [serialize_message(m) for m in messages]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        with BagWriter(Path(tmp) / "objects") as writer:
            writer.add_topic("/odom", "nav_msgs/msg/Odometry")
            for i, msg in enumerate(messages):
                writer.write("/odom", msg, T0_NS + i * STEP_NS)
        t_objects = time.perf_counter() - start
        start = time.perf_counter()
        with BagWriter(Path(tmp) / "bytes") as writer:
            writer.add_topic("/odom", "nav_msgs/msg/Odometry")
            for i, data in enumerate(payloads):
                writer.write("/odom", data, T0_NS + i * STEP_NS)
        t_bytes = time.perf_counter() - start
        size = (Path(tmp) / "objects" / "objects_0.mcap").stat().st_size
        start = time.perf_counter()
        read = sum(1 for _ in read_bag(Path(tmp) / "objects"))
        t_read = time.perf_counter() - start
    return {
        "odometry_cdr_bytes": len(canonical_cdr("nav_msgs/msg/Odometry", payloads[0])),
        "odometry_file_bytes_per_message_zstd": round(size / n, 1),
        "write_msgs_per_s_rclpy_objects": round(n / t_objects),
        "write_MB_per_s_rclpy_objects": round(n * len(payloads[0]) / t_objects / 1e6, 1),
        "write_msgs_per_s_cdr_bytes": round(n / t_bytes),
        "read_decode_msgs_per_s": round(read / t_read),
    }


def _time_publishes(publisher: Any, n: int) -> float:
    """Mean wall time of one publish() of a prebuilt Odometry [s]."""
    msg = _odometry(1)
    start = time.perf_counter()
    for _ in range(n):
        publisher.publish(msg)
    return (time.perf_counter() - start) / n


def _wait_subscriptions(publisher: Any, count: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() != count:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{publisher.topic_name}: {publisher.get_subscription_count()} subscriptions after "
                               f"{timeout_s:g} s, expected {count}")
        time.sleep(0.02)


def foxglove_figures(domain_id: int, port: int = 18770, n: int = 10000) -> dict[str, float]:
    """publish() cost of /odom without the bridge, with an idle bridge + client, with the bridge reading for a
    stalled client (see the module docstring); ROS_DOMAIN_ID ``domain_id``, bridge on 127.0.0.1:``port``."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    saved = {key: os.environ.get(key) for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # for rcl's init
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("bench_foxglove", context=context, enable_rosout=False)
    bridge: subprocess.Popen[bytes] | None = None
    try:
        publisher = node.create_publisher(Odometry, "/odom", qos)
        before = _time_publishes(publisher, n)
        bridge = subprocess.Popen([sys.executable, "-m", "ea_bringup.foxglove_node", "--ros-args", "-p",
                                   f"port:={port}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 20.0
        while True:  # the bridge needs a moment to start
            try:
                client = connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol(FOXGLOVE_SUBPROTOCOL)],
                                 open_timeout=2.0, max_size=None, legacy=True)
                break
            except OSError:
                if time.monotonic() > deadline or bridge.poll() is not None:
                    raise
                time.sleep(0.1)
        with client:
            channels: dict[str, int] = {}
            while "/odom" not in channels:
                message = client.recv(timeout=10.0)
                if isinstance(message, str) and json.loads(message).get("op") == "advertise":
                    channels.update({c["topic"]: c["id"] for c in json.loads(message)["channels"]})
            idle = _time_publishes(publisher, n)  # connected, watching nothing: the bridge reads nothing
            client.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels["/odom"]}]}))
            _wait_subscriptions(publisher, 1)
            watched = _time_publishes(publisher, n)  # the bridge reads; its client never reads (stalled)
        bridge.terminate()
        bridge.wait(timeout=10.0)
        _wait_subscriptions(publisher, 0)
        after = _time_publishes(publisher, n)
    finally:
        if bridge is not None and bridge.poll() is None:
            bridge.kill()
            bridge.wait(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for key, value in saved.items():  # the caller's environment as it was
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    base = 0.5 * (before + after)
    return {
        "publish_us_no_bridge_before": round(before * 1e6, 2),
        "publish_us_no_bridge_after": round(after * 1e6, 2),
        "publish_us_bridge_idle_client": round(idle * 1e6, 2),
        "publish_us_bridge_reading_stalled_client": round(watched * 1e6, 2),
        "ratio_bridge_idle": round(idle / base, 2),
        "ratio_bridge_reading": round(watched / base, 2),
    }


def extra_figures(domain_id: int, port: int = 18770) -> dict[str, Any]:
    """Everything of this module as one dict (what scripts/bench.py records under ``extra``)."""
    return {"load_before": round(os.getloadavg()[0], 2), "bag": bag_figures(),
            "foxglove": foxglove_figures(domain_id, port), "load_after": round(os.getloadavg()[0], 2)}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain-id", type=int, default=135, help="ROS_DOMAIN_ID of the Foxglove figures")
    parser.add_argument("--port", type=int, default=18770, help="port of the Foxglove bridge (127.0.0.1)")
    args = parser.parse_args(argv)
    print(json.dumps(extra_figures(args.domain_id, args.port), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
