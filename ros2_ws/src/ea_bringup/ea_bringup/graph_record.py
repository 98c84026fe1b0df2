"""Read a graph run's bag back into arrays / a FlightRecord (ROS-free: mcap-ros2 decoded messages).

Stamps, not log times, index the steps: row k of every per-step array is the message stamped t_k.
The delivered wrench u_act comes from /sim/applied_wrench (NaN in bags recorded before it existed).
Not in the bag (NaN): NEES, and the EKF's attitude variances in body axes (the bag has the
world-axes pose covariance); the twist variances are exact.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from ea_model.reference_state import reference_from_setpoint

from ea_bringup.bag import RUN_CONFIG_METADATA_NAME, _bag_files, read_bag, read_bag_metadata
from ea_bringup.closed_loop import FlightRecord
from ea_bringup.loop_config import FlightConfig


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _v(v) -> list[float]:
    return [v.x, v.y, v.z]


def _odom_state(m) -> list[float]:
    p, tw = m.pose.pose, m.twist.twist
    q = p.orientation
    return [*_v(p.position), *_v(tw.linear), q.w, q.x, q.y, q.z, *_v(tw.angular)]


def bag_arrays(bag_dir: Path | str, topics: Iterable[str] | None = None) -> dict[str, dict[int, object]]:
    """``{topic: {stamp_ns: row}}`` of the per-step topics (rows as lists / dicts, see below)."""
    out: dict[str, dict[int, object]] = {}
    for topic, _type, _t, m in read_bag(bag_dir, topics=topics):
        rows = out.setdefault(topic, {})
        if topic in ("/sim/ground_truth", "/odom"):
            rows[_ns(m.header.stamp)] = (_odom_state(m), list(m.twist.covariance), list(m.pose.covariance))
        elif topic in ("/cmd", "/sim/applied_wrench"):
            w = m.wrench
            rows[_ns(m.header.stamp)] = [w.force.z, w.torque.x, w.torque.y, w.torque.z]
        elif topic == "/reference":
            pt = m.points[0]
            tr = pt.transforms[0]
            rows[_ns(m.header.stamp)] = (
                _v(tr.translation), [tr.rotation.w, tr.rotation.x, tr.rotation.y, tr.rotation.z],
                _v(pt.velocities[0].linear), _v(pt.accelerations[0].linear), _v(pt.velocities[0].angular),
                _v(pt.accelerations[0].angular))
        elif topic == "/controller/diagnostics":
            rows[_ns(m.header.stamp)] = {kv.key: kv.value for kv in m.status[0].values}
        elif topic == "/clock":
            rows[_ns(m.clock)] = None
    return out


RECORD_TOPICS = ("/sim/ground_truth", "/odom", "/cmd", "/reference", "/controller/diagnostics")


def record_from_bag(bag_dir: Path | str, config: FlightConfig,
                    data: dict[str, dict[int, object]] | None = None) -> FlightRecord:
    """The FlightRecord of a graph run (steps where every per-step topic is present).

    ``data``: what :func:`bag_arrays` already read of RECORD_TOPICS and /sim/applied_wrench (the bag
    is then not read again).
    """
    topics = RECORD_TOPICS
    if data is None:
        data = bag_arrays(bag_dir, (*topics, "/sim/applied_wrench"))
    stamps = sorted(set.intersection(*(set(data.get(t, {})) for t in topics)))
    applied = data.get("/sim/applied_wrench", {})
    nan4 = [np.nan] * 4
    dt = config.settings.dt
    n = len(stamps)
    x_true = np.array([data["/sim/ground_truth"][s][0] for s in stamps]).reshape(n, 13)
    x_hat = np.array([data["/odom"][s][0] for s in stamps]).reshape(n, 13)
    pdiag = np.full((n, 12), np.nan)
    for i, s in enumerate(stamps):
        twist = np.array(data["/odom"][s][1]).reshape(6, 6)
        pose = np.array(data["/odom"][s][2]).reshape(6, 6)
        pdiag[i, 0:3] = np.diag(pose)[0:3]
        pdiag[i, 3:6] = np.diag(twist)[0:3]
        pdiag[i, 9:12] = np.diag(twist)[3:6]
    ref12 = []
    for s in stamps:
        pos, q, vel, acc, rates, dw = data["/reference"][s]
        ref12.append(reference_from_setpoint(s * 1e-9, pos, q, vel, acc, rates, dw, config.vehicle).state12())
    diags = [data["/controller/diagnostics"][s] for s in stamps]
    return FlightRecord(
        time=np.array([round(s / (dt * 1e9)) * dt for s in stamps]),
        x_true=x_true,
        x_hat=x_hat,
        covariance_diag=pdiag,
        reference12=np.array(ref12).reshape(n, 12),
        u_cmd=np.array([data["/cmd"][s] for s in stamps]).reshape(n, 4),
        u_act=np.array([applied.get(s, nan4) for s in stamps], dtype=float).reshape(n, 4),
        det_correlation=np.array([float(d["det_corr"]) for d in diags]),
        awareness_norm=np.array([float(d["delta_norm"]) for d in diags]),
        ea_active=np.array([d["mode"] == "ea" for d in diags], dtype=bool),
        saturated=np.array([d["saturated"] == "true" for d in diags], dtype=bool),
        nees=np.full(n, np.nan),
    )


def raw_messages(bag_dir: Path | str, topics: Iterable[str] | None = None) -> Iterable[tuple[str, bytes]]:
    """``(topic, CDR payload)`` of every message (of ``topics``), in log-time order, undecoded."""
    from mcap.reader import make_reader

    wanted = set(topics) if topics is not None else None
    for path in _bag_files(bag_dir):
        with open(path, "rb") as stream:
            for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                if wanted is None or channel.topic in wanted:
                    yield channel.topic, bytes(message.data)


def resolve_run(run_or_bag: Path | str) -> tuple[Path, str]:
    """A run dir (with ``bag/``) or a bag dir → ``(bag_dir, text of the run's params file)``.

    The params file text is the one stored in the bag (``params_file_text`` of the run-config
    metadata); failing that, the run dir's ``params.yaml``.
    """
    path = Path(run_or_bag)
    bag_dir = path / "bag" if (path / "bag").is_dir() else path
    if not bag_dir.is_dir():
        raise FileNotFoundError(f"{run_or_bag}: neither a run dir (with bag/) nor a bag dir")
    text = read_bag_metadata(bag_dir).get(RUN_CONFIG_METADATA_NAME, {}).get("params_file_text")
    if not text:
        for candidate in (bag_dir / "params.yaml", bag_dir.parent / "params.yaml"):
            if candidate.is_file():
                text = candidate.read_text()
                break
    if not text:
        raise FileNotFoundError(f"{run_or_bag}: no stored configuration (bag metadata or params.yaml)")
    return bag_dir, text


def odom_payloads(bag_dir: Path | str) -> dict[int, tuple[object, bytes]]:
    """``{stamp_ns: (odometry row as in bag_arrays, CDR payload)}`` of /odom."""
    decoded = ((m, _ns(m.header.stamp)) for topic, _type, _t, m in read_bag(bag_dir) if topic == "/odom")
    out = {}
    for (m, stamp), (_topic, data) in zip(decoded, raw_messages(bag_dir, ("/odom",)), strict=True):
        out[stamp] = ((_odom_state(m), list(m.twist.covariance), list(m.pose.covariance)), data)
    return out


def odom_difference(recorded_bag: Path | str, replayed_bag: Path | str) -> dict[str, object]:
    """Recorded vs re-estimated /odom, matched by stamp: max |Δ| over the state and both covariances,
    how many payloads are bit-identical, and the stamps present in only one bag."""
    a, b = odom_payloads(recorded_bag), odom_payloads(replayed_bag)
    common = sorted(set(a) & set(b))
    diff = 0.0
    for s in common:
        for xa, xb in zip(a[s][0], b[s][0], strict=True):
            diff = max(diff, float(np.max(np.abs(np.asarray(xa, dtype=float) - np.asarray(xb, dtype=float)))))
    return {"steps": len(common), "max_abs_diff": diff,
            "identical_payloads": sum(1 for s in common if a[s][1] == b[s][1]),
            "only_recorded": sorted(set(a) - set(b)), "only_replayed": sorted(set(b) - set(a))}
