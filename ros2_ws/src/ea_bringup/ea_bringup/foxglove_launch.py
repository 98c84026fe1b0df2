"""Start the Foxglove bridge (ea_bringup.foxglove_node) beside a flight, in its own process (ROS-free launcher)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from ea_bringup.graph import child_environment, stop_processes


@dataclass
class Bridge:
    """A running bridge process."""

    process: subprocess.Popen[bytes]
    log: Path

    def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL by PID."""
        stop_processes({"foxglove": self.process})


def start_bridge(port: int, host: str, domain_id: int, namespace: str, out_dir: Path | str) -> Bridge:
    """Start the bridge listening on host:port for the graph of ``domain_id`` (and ``namespace``)."""
    if not 0 <= port <= 65535:
        raise ValueError(f"--foxglove port {port}: allowed 0..65535")
    out_dir = Path(out_dir)
    (out_dir / "logs").mkdir(parents=True, exist_ok=True)
    log = out_dir / "logs" / "foxglove.log"
    cmd = [sys.executable, "-m", "ea_bringup.foxglove_node", "--ros-args", "-p", f"port:={port}", "-p", f"host:={host}"]
    ns = namespace.strip("/")
    if ns:
        cmd += ["-r", f"__ns:=/{ns}"]
    cmd = ["nice", "-n", "10", *cmd]  # an observer: never in the way of the flight's own processes
    with open(log, "wb") as handle:
        process = subprocess.Popen(cmd, env=child_environment(domain_id), stdin=subprocess.DEVNULL, stdout=handle,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    from ea_bringup.foxglove_node import exposure_warning  # imports rclpy and the bridge: only with --foxglove

    warning = exposure_warning(host, port)
    if warning:
        print(f"foxglove: WARNING: {warning}", file=sys.stderr, flush=True)
    print(f"foxglove: live on ws://{host}:{port} (Foxglove app: Open connection → Foxglove WebSocket); log {log}",
          file=sys.stderr, flush=True)
    return Bridge(process, log)
