"""Benchmark (not a test): fixed-layout CDR codecs vs rclpy message objects, Odometry, µs per message.

    source scripts/env.sh && python ros2_ws/src/ea_bag/test/bench_codec.py    # from the repository root

Prints one JSON object: the best of ``--repeat`` runs of each variant, in µs per message, and ratios
against (a) for encoding and (d) for decoding, plus the machine load (``os.getloadavg``) so figures
from different runs can be judged.

Encoding: (a) a new rclpy Odometry built field by field (as ea_ros.ros_messages.state_to_odometry does)
+ serialize_message; (b) one pre-built Odometry, fields/arrays assigned, + serialize_message;
(c) FixedLayout.encode, encode_into a reused buffer, and encode_into + bytes() (rclpy's publish takes
bytes, not bytearray).  Decoding: (d) deserialize_message + fields into a numpy array; (e)
FixedLayout.decode; (f) FixedLayout.decode_many, per message.  Bag side: BagWriter.write of codec bytes
on a ``canonical=True`` topic vs the canonicalization walk, and reading a bag's /odom into arrays
with read_bag (mcap-ros2 decode) vs read_bag_once + topic_arrays.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from ea_bag import BagWriter, odometry_layout, read_bag, read_bag_once, topic_arrays
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

NS = 1_000_000_000
T0 = 1_700_000_000_000_000_000


def best_us(run: Callable[[], object], n: int, repeat: int) -> float:
    """Best-of-``repeat`` wall time of ``run()`` (which handles ``n`` messages), in µs per message."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times) / n * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=5000, help="messages per timed run")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per variant (best is kept)")
    args = parser.parse_args()
    n, repeat = args.n, args.repeat
    layout = odometry_layout()
    rng = np.random.default_rng(0)
    values = rng.normal(size=(n, layout.size))
    stamps = T0 + np.arange(n, dtype=np.int64) * 1_000_000
    stamp_list = stamps.tolist()
    pcov, lin = layout.span("pose.covariance"), layout.span("twist.twist.linear")
    ang, tcov = layout.span("twist.twist.angular"), layout.span("twist.covariance")

    # -- encoding -----------------------------------------------------------------------------------
    def build_and_serialize() -> list[bytes]:  # (a)
        out = []
        for k in range(n):
            v = values[k]
            msg = Odometry()
            msg.header.stamp = Time(sec=stamp_list[k] // NS, nanosec=stamp_list[k] % NS)
            msg.header.frame_id = "world"
            msg.child_frame_id = "base_link"
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            p.x, p.y, p.z = float(v[0]), float(v[1]), float(v[2])
            q.x, q.y, q.z, q.w = float(v[3]), float(v[4]), float(v[5]), float(v[6])
            msg.pose.covariance = v[pcov].tolist()
            tl, ta = msg.twist.twist.linear, msg.twist.twist.angular
            tl.x, tl.y, tl.z = float(v[43]), float(v[44]), float(v[45])
            ta.x, ta.y, ta.z = float(v[46]), float(v[47]), float(v[48])
            msg.twist.covariance = v[tcov].tolist()
            out.append(serialize_message(msg))
        return out

    reused = Odometry()
    reused.header.frame_id, reused.child_frame_id = "world", "base_link"

    def reuse_and_serialize() -> list[bytes]:  # (b)
        out = []
        msg = reused
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        tl, ta = msg.twist.twist.linear, msg.twist.twist.angular
        stamp = msg.header.stamp
        for k in range(n):
            v = values[k]
            stamp.sec, stamp.nanosec = divmod(stamp_list[k], NS)
            p.x, p.y, p.z, q.x, q.y, q.z, q.w = v[:7].tolist()
            msg.pose.covariance = v[pcov]
            tl.x, tl.y, tl.z, ta.x, ta.y, ta.z = v[43:49].tolist()
            msg.twist.covariance = v[tcov]
            out.append(serialize_message(msg))
        return out

    def codec_encode() -> list[bytes]:  # (c)
        encode = layout.encode
        return [encode(stamp_list[k], values[k]) for k in range(n)]

    buffer = layout.new_buffer()

    def codec_encode_into() -> None:  # (c')
        encode_into = layout.encode_into
        for k in range(n):
            encode_into(buffer, stamp_list[k], values[k])

    def codec_encode_into_bytes() -> list[bytes]:  # (c'')
        encode_into = layout.encode_into
        out = []
        for k in range(n):
            encode_into(buffer, stamp_list[k], values[k])
            out.append(bytes(buffer))
        return out

    ours = codec_encode()
    assert build_and_serialize()[7] == reuse_and_serialize()[7] == ours[7]  # same message bytes all ways
    enc = {
        "a_rclpy_build_field_by_field_serialize": best_us(build_and_serialize, n, repeat),
        "b_rclpy_reuse_assign_arrays_serialize": best_us(reuse_and_serialize, n, repeat),
        "c_codec_encode": best_us(codec_encode, n, repeat),
        "c_codec_encode_into_reused_buffer": best_us(codec_encode_into, n, repeat),
        "c_codec_encode_into_then_bytes": best_us(codec_encode_into_bytes, n, repeat),
    }

    # -- decoding -----------------------------------------------------------------------------------
    rclpy_payloads = build_and_serialize()

    def rclpy_decode() -> np.ndarray:  # (d)
        out = np.empty((n, layout.size))
        for k, payload in enumerate(rclpy_payloads):
            msg = deserialize_message(payload, Odometry)
            row = out[k]
            pp, qq = msg.pose.pose.position, msg.pose.pose.orientation
            row[0:7] = (pp.x, pp.y, pp.z, qq.x, qq.y, qq.z, qq.w)
            row[pcov] = msg.pose.covariance
            tw = msg.twist.twist
            row[lin] = (tw.linear.x, tw.linear.y, tw.linear.z)
            row[ang] = (tw.angular.x, tw.angular.y, tw.angular.z)
            row[tcov] = msg.twist.covariance
            _ = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        return out

    def codec_decode() -> list[tuple[int, np.ndarray]]:  # (e)
        decode = layout.decode
        return [decode(p) for p in ours]

    def codec_decode_many() -> tuple[np.ndarray, np.ndarray]:  # (f)
        return layout.decode_many(ours)

    assert np.array_equal(rclpy_decode(), codec_decode_many()[1])
    dec = {
        "d_rclpy_deserialize_read_fields": best_us(rclpy_decode, n, repeat),
        "e_codec_decode": best_us(codec_decode, n, repeat),
        "f_codec_decode_many_per_message": best_us(codec_decode_many, n, repeat),
    }

    # -- bag writing and reading ---------------------------------------------------------------------
    with tempfile.TemporaryDirectory() as tmp:
        counter = iter(range(10**6))

        def write_bag(canonical: bool) -> Callable[[], None]:
            def run() -> None:
                with BagWriter(Path(tmp) / f"w{next(counter)}") as writer:
                    writer.add_topic("/odom", layout.type_name, canonical=canonical)
                    for k in range(n):
                        writer.write("/odom", ours[k], stamp_list[k])

            return run

        bag = {
            "bag_write_canonical_topic": best_us(write_bag(True), n, repeat),
            "bag_write_with_canonicalization_walk": best_us(write_bag(False), n, repeat),
        }
        bag_dir = Path(tmp) / "w0"  # written by the first timed run above

        def read_decoded() -> np.ndarray:
            rows = []
            for _topic, _type, _t, m in read_bag(bag_dir, topics=["/odom"]):
                pp, qq, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
                rows.append([pp.x, pp.y, pp.z, qq.x, qq.y, qq.z, qq.w, *m.pose.covariance,
                             tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z,
                             *m.twist.covariance])
            return np.array(rows)

        def read_arrays() -> np.ndarray:
            return topic_arrays(read_bag_once(bag_dir, ["/odom"]), "/odom", layout)[2]

        assert np.array_equal(read_decoded(), read_arrays())
        bag["bag_read_mcap_ros2_decode_fields"] = best_us(read_decoded, n, max(1, repeat // 2))
        bag["bag_read_once_topic_arrays"] = best_us(read_arrays, n, repeat)

    result = {
        "message": f"{layout.type_name} ({layout.size} float64, {layout.nbytes} bytes)",
        "messages_per_run": n,
        "repeat_best_of": repeat,
        "loadavg_1_5_15": [round(x, 2) for x in os.getloadavg()],
        "us_per_message": {k: round(v, 3) for k, v in {**enc, **dec, **bag}.items()},
        "encode_speedup_vs_a": {k: round(enc["a_rclpy_build_field_by_field_serialize"] / v, 1) for k, v in enc.items()},
        "decode_speedup_vs_d": {k: round(dec["d_rclpy_deserialize_read_fields"] / v, 1) for k, v in dec.items()},
        "bag_write_walk_cost_ratio": round(
            bag["bag_write_with_canonicalization_walk"] / bag["bag_write_canonical_topic"], 2
        ),
        "bag_read_speedup": round(bag["bag_read_mcap_ros2_decode_fields"] / bag["bag_read_once_topic_arrays"], 1),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
