"""Start-up settings of the graph: the Fast DDS profile every node loads is accepted whole, and says what it should.

A profile Fast DDS cannot parse is not fatal: the node starts with the defaults and prints ``[XMLPARSER
Error]`` (a slow start-up, and the 3 s heartbeat at the end of a run, would come back silently). So a real
rclpy participant is created here with the profile ea_bringup.graph writes (ROS_DOMAIN_ID 49, LOCALHOST
discovery), and its output must be clean. The speed itself is measured by ``scripts/bench.py --only startup``.
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from ea_bringup.graph import (
    DISCOVERY_ANNOUNCEMENT_S,
    DISCOVERY_ANNOUNCEMENTS,
    FASTDDS_PROFILE,
    child_environment,
)

PROBE = """
import rclpy
rclpy.init()
node = rclpy.create_node("ea_profile_probe")
publisher = node.create_publisher(__import__("std_msgs.msg").msg.Empty, "ea_profile_probe", 10)
node.destroy_node()
rclpy.shutdown()
print("participant ok")
"""

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_profile_values() -> None:
    root = ET.fromstring(FASTDDS_PROFILE)
    participant = root.find(f"{NS}profiles/{NS}participant")
    assert participant is not None and participant.get("is_default_profile") == "true"
    announcements = participant.find(f"{NS}rtps/{NS}builtin/{NS}discovery_config/{NS}initialAnnouncements")
    assert announcements is not None
    assert int(announcements.findtext(f"{NS}count", "0")) == DISCOVERY_ANNOUNCEMENTS
    period = announcements.find(f"{NS}period")
    assert period is not None
    seconds = int(period.findtext(f"{NS}sec", "0")) + int(period.findtext(f"{NS}nanosec", "0")) * 1e-9
    assert abs(seconds - DISCOVERY_ANNOUNCEMENT_S) < 1e-9
    assert DISCOVERY_ANNOUNCEMENT_S * DISCOVERY_ANNOUNCEMENTS >= 5.0  # covers a slow start-up
    # nothing that would widen discovery beyond the host: no locators, no transports, no peers lists
    text = FASTDDS_PROFILE.lower()
    for tag in ("locator", "transport", "initialpeers", "multicast", "interfacewhitelist", "interfaces"):
        assert f"<{tag}" not in text, tag


def test_fast_dds_accepts_the_profile(tmp_path: Path) -> None:
    profile = tmp_path / "fastdds.xml"
    profile.write_text(FASTDDS_PROFILE)
    env = child_environment(49, profile)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)  # even if set outside
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=60)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "participant ok" in done.stdout
    assert "XMLPARSER" not in output and "Error" not in output, output
