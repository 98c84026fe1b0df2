"""The topics of the flight graph: one table of name, type, wire layout, QoS, publisher and subscribers.

ROS-free (plain data): the supervisor derives from it how many subscriptions each publisher must see
matched before the flight starts, the recorder what it records, the nodes their publishers and
subscriptions, and the analysis which topic holds what. Names are *relative* (``odom``), so a
namespace pushed onto the nodes (``run.py --namespace uav1``) moves the whole graph, ``clock``
included; ``/rosout`` and ``/parameter_events`` are rcl's own absolute topics.

Frames (REP-103/105): ENU ``world``, FLU ``base_link``; every stamp is simulation time t_k = k dt.
What each message carries (float layouts: the layouts in ea_model: ODOM_* (state), IMU_*/POSE_*/TWIST_*
(sensor_suite), SETPOINT_* (reference_state), WRENCH_* (mixer)):

* ``clock`` — the simulation time of step k (the sim owns it).
* ``sim/ground_truth`` — true pose in ``world`` and twist (v^B, ω^B) in ``base_link``; covariances zero
  (exact).
* ``sim/applied_wrench`` — the wrench the rotors deliver at t_k (after saturation and lag).
* ``imu`` — gyro ω^B, specific force f^B/m and the AHRS attitude; a quantity not sampled at t_k has
  covariance[0] = -1 (REP-145 "not provided"); covariances σ² I₃.
* ``position`` — a position fix (covariance σ² I₃); its orientation is not measured: identity with
  variance 1e12 (REP-145's large covariance for an unknown quantity).
* ``velocity`` — body velocity v^B (covariance σ² I₃); angular rate not measured: variance 1e12.
* ``odom`` — the estimate: pose covariance over (ξ^I, attitude about the world axes), full 6x6 twist
  covariance over (v^B, ω^B) (what EA uses).
* ``reference`` — one trajectory point: transform (position, attitude), velocities (world velocity,
  body rates), accelerations (world acceleration, body angular acceleration); published ahead of the
  clock (a trajectory is a plan).
* ``cmd`` — force.z = collective thrust, torque = body torques.
* ``controller/diagnostics`` — per control step: det Σ̄, ‖Δ(η)‖, mode, saturation, Σ̄ block statistics,
  EA's command change per channel.
* ``sim/step`` — the sim's done manifest after the last step: steps flown, messages per topic, stop
  reason, real-time late steps and largest lag.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Role(StrEnum):
    """The processes of a flight graph."""

    SIM = "sim"
    ESTIMATOR = "estimator"
    REFERENCE = "reference"
    CONTROLLER = "controller"
    RECORDER = "recorder"
    REPLAY = "replay"


class Qos(StrEnum):
    """QoS families: PROTOCOL = RELIABLE, KEEP_ALL in lockstep (nothing may be dropped; a slow reader
    back-pressures the writer) and RELIABLE, KEEP_LAST(REAL_TIME_DEPTH) in real time (a writer never
    blocks or fails; a reader more than that many samples behind loses the oldest); ROSOUT = rcl's
    TRANSIENT_LOCAL log topic; SYSTEM = rcl's volatile parameter events."""

    PROTOCOL = "protocol"
    ROSOUT = "rosout"
    SYSTEM = "system"


REAL_TIME_DEPTH = 1000
"""History depth of the protocol topics in real time: 1 s of samples at 1 kHz."""


@dataclass(frozen=True)
class Topic:
    """One topic of the graph."""

    name: str  # relative name, or absolute for rcl's own topics
    type_name: str
    publisher: Role | None  # None: every node (rcl's own topics)
    subscribers: tuple[Role, ...]
    qos: Qos = Qos.PROTOCOL
    per_step: bool = False  # one message per control step (or per physics step, see `physics_rate`)
    physics_rate: bool = False  # one message per physics step


CLOCK = Topic("clock", "rosgraph_msgs/msg/Clock", Role.SIM, (Role.REFERENCE, Role.RECORDER), per_step=True,
              physics_rate=True)
GROUND_TRUTH = Topic("sim/ground_truth", "nav_msgs/msg/Odometry", Role.SIM, (Role.RECORDER,), per_step=True,
                     physics_rate=True)
APPLIED_WRENCH = Topic("sim/applied_wrench", "geometry_msgs/msg/WrenchStamped", Role.SIM, (Role.RECORDER,),
                       per_step=True, physics_rate=True)
IMU = Topic("imu", "sensor_msgs/msg/Imu", Role.SIM, (Role.ESTIMATOR, Role.RECORDER))
POSITION = Topic("position", "geometry_msgs/msg/PoseWithCovarianceStamped", Role.SIM, (Role.ESTIMATOR, Role.RECORDER))
VELOCITY = Topic("velocity", "geometry_msgs/msg/TwistWithCovarianceStamped", Role.SIM,
                 (Role.ESTIMATOR, Role.RECORDER))
SIM_STEP = Topic("sim/step", "diagnostic_msgs/msg/DiagnosticArray", Role.SIM,
                 (Role.ESTIMATOR, Role.REFERENCE, Role.CONTROLLER, Role.RECORDER))
ODOM = Topic("odom", "nav_msgs/msg/Odometry", Role.ESTIMATOR, (Role.CONTROLLER, Role.SIM, Role.RECORDER, Role.REPLAY))
REFERENCE = Topic("reference", "trajectory_msgs/msg/MultiDOFJointTrajectory", Role.REFERENCE,
                  (Role.CONTROLLER, Role.SIM, Role.RECORDER), per_step=True)
CMD = Topic("cmd", "geometry_msgs/msg/WrenchStamped", Role.CONTROLLER, (Role.SIM, Role.ESTIMATOR, Role.RECORDER),
            per_step=True)
CONTROLLER_DIAGNOSTICS = Topic("controller/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Role.CONTROLLER,
                               (Role.RECORDER,), per_step=True)
PARAMETER_EVENTS = Topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent", None, (Role.RECORDER,),
                         qos=Qos.SYSTEM)
ROSOUT = Topic("/rosout", "rcl_interfaces/msg/Log", None, (Role.RECORDER,), qos=Qos.ROSOUT)

TOPICS: tuple[Topic, ...] = (CLOCK, GROUND_TRUTH, APPLIED_WRENCH, IMU, POSITION, VELOCITY, SIM_STEP, ODOM, REFERENCE,
                             CMD, CONTROLLER_DIAGNOSTICS, PARAMETER_EVENTS, ROSOUT)
BY_NAME = {topic.name: topic for topic in TOPICS}
SENSOR_TOPICS = (IMU, POSITION, VELOCITY)
#: What a replay republishes into a graph without the sim (scripts/replay.py).
REPLAYABLE = (IMU, POSITION, VELOCITY, CMD)

#: Nodes that run on the simulation clock (rclpy's use_sim_time subscription to /clock counts as a subscriber).
SIM_TIME_ROLES = (Role.ESTIMATOR, Role.REFERENCE, Role.CONTROLLER, Role.RECORDER)


def resolve(name: str, namespace: str = "") -> str:
    """The absolute name of a relative topic under ``namespace`` ('' = root)."""
    if name.startswith("/"):
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


def published_by(role: Role) -> tuple[Topic, ...]:
    """The graph topics ``role`` publishes (the sim's done manifest included; rcl's own topics excluded)."""
    return tuple(t for t in TOPICS if t.publisher == role)


#: Topics a node subscribes only in some configurations (see controller_inputs).
OPTIONAL_INPUTS: dict[Role, tuple[Topic, ...]] = {Role.CONTROLLER: (IMU, GROUND_TRUTH)}


def controller_inputs(sensor_based: bool, flies_on_truth: bool) -> tuple[Topic, ...]:
    """What the controller subscribes besides odom and reference: imu for a sensor-based ẋ̂, the ground truth
    when it flies on the truth (controller.xdot_source, controller.state_source)."""
    return (*((IMU,) if sensor_based else ()), *((GROUND_TRUTH,) if flies_on_truth else ()))


def expected_subscribers(roles: tuple[Role, ...] | list[Role],
                         extra: dict[Role, tuple[Topic, ...]] | None = None) -> dict[Role, dict[str, int]]:
    """Per node, per topic it publishes: how many subscriptions must match before it may start.

    A replay stands in for the sim (it publishes clock, the sensor topics and cmd); every node on
    the simulation clock adds rclpy's own /clock subscription; ``extra`` lists the optional inputs a
    node subscribes in this flight (e.g. ``{Role.CONTROLLER: controller_inputs(...)}``).
    """
    present = set(roles)
    additional = {topic.name: [role for role, topics in (extra or {}).items() if topic in topics and role in present]
                  for topic in TOPICS}
    out: dict[Role, dict[str, int]] = {}
    for role in present:
        topics = published_by(Role.SIM if role == Role.REPLAY else role)
        if role == Role.REPLAY:
            topics = (*(t for t in topics if t in (CLOCK, SIM_STEP, *SENSOR_TOPICS)), CMD)
        counts = {}
        for topic in topics:
            n = sum(1 for s in topic.subscribers if s in present) + len(additional[topic.name])
            if topic is CLOCK:
                n += sum(1 for r in SIM_TIME_ROLES if r in present)
            if topic is CMD and role == Role.REPLAY:
                n = sum(1 for s in (Role.ESTIMATOR, Role.RECORDER) if s in present)
            counts[topic.name] = n
        out[role] = counts
    return out
