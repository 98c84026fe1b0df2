"""The closed sets of the stack, as string enums: one definition per vocabulary word.

Each member compares equal to its string value (``Mode.EA == "ea"``), so ROS string parameters,
YAML presets and JSON results carry the plain value, while code that reads a configuration gets a
typed member. A config field annotated with one of these enums accepts exactly its values (see
:func:`ea_model.config.check_value`); the allowed values in error messages and parameter
descriptors come from the enum.
"""

from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    """Controller mode: nominal INDI or estimation-aware INDI (eq:u_EA)."""

    BASELINE = "baseline"
    EA = "ea"


class VirtualInputLaw(StrEnum):
    """Law for the virtual input ν: the public code's LQR or the text's flatness cascade."""

    LQR = "lqr"
    FLATNESS = "flatness"


class ReferenceKind(StrEnum):
    """Reference trajectory: tilted lemniscate, hover at the center, or the lateral velocity step."""

    LEMNISCATE = "lemniscate"
    HOVER = "hover"
    LATERAL_STEP = "lateral_step"


class ReferenceStart(StrEnum):
    """How a lemniscate starts: in motion on the curve, or at rest with a time-scaling ramp."""

    ON_REFERENCE = "on_reference"
    FROM_HOVER = "from_hover"


class YawMode(StrEnum):
    """Lemniscate heading: tangent to the horizontal path, or zero."""

    TANGENT = "tangent"
    ZERO = "zero"


class FaultKind(StrEnum):
    """Sensor fault kinds of ``sim.faults`` (see :mod:`ea_sim.faults`)."""

    POSITION_OUTAGE = "position_outage"
    IMU_DROPOUT = "imu_dropout"
    ATTITUDE_DROPOUT = "attitude_dropout"
    POSITION_OUTLIER = "position_outlier"
    NOISE_SCALE = "noise_scale"
    SENSOR_DELAY = "sensor_delay"


class Sensor(StrEnum):
    """The simulated sensors (one noise source each; the IMU carries gyro and accelerometer)."""

    IMU = "imu"
    ATTITUDE = "attitude"
    POSITION = "position"
    VELOCITY = "velocity"


class Backend(StrEnum):
    """Where a flight runs: the ROS 2 node graph, or the ROS-free loop in one process."""

    GRAPH = "graph"
    CORE = "core"


class Saturation(StrEnum):
    """What limits the delivered wrench: the four rotors' thrust range, or a per-component box (public code)."""

    ROTOR = "rotor"
    WRENCH_BOX = "wrench_box"


class ActuatorLag(StrEnum):
    """First-order actuator lag: exact exponential inside the step, or the public code's forward Euler."""

    EXACT = "exact"
    EULER = "euler"


class DampingLaw(StrEnum):
    """Rotational damping: linear in the body rates (−D_ω ω), or scaled by the speed (−D_ω ‖v‖ ω, public code)."""

    LINEAR = "linear"
    SPEED_SCALED = "speed_scaled"


class CovariancePropagation(StrEnum):
    """EKF covariance prediction: the discrete transition Φ = exp(FΔt), or the public code's P = F P Fᵀ + Q
    with the continuous Jacobian F (reproduces the code; not a recommended filter)."""

    DISCRETE = "discrete"
    CONTINUOUS_JACOBIAN = "continuous_jacobian"


class InitialCommand(StrEnum):
    """The wrench the rotors deliver at t = 0: the reference's collective thrust, m g, or nothing (public code)."""

    REFERENCE = "reference"
    HOVER = "hover"
    ZERO = "zero"


class XdotSource(StrEnum):
    """Where INDI's state derivative ẋ̂ = (v̇^B, ω̇^B) comes from: the model at u_{k-1}, the derivative of the
    estimate, or the IMU (accelerometer and differentiated gyro, low-pass filtered with the actuator state)."""

    MODEL = "model"
    OBSERVER = "observer"
    SENSOR = "sensor"


class StateSource(StrEnum):
    """What state the controller flies on: the estimate (/odom) or the ground truth (Σ still from /odom)."""

    ESTIMATE = "estimate"
    TRUTH = "truth"


class ReferenceConstruction(StrEnum):
    """How the reference attitude and rates follow from the flat outputs: exact differential flatness, or the
    public code's f_Trajectory.m (roll/pitch split of the yaw-frame acceleration, numerical rates)."""

    FLATNESS = "flatness"
    PAPER_CODE = "paper_code"


class AttitudeResidual(StrEnum):
    """The EKF's attitude innovation: the wrap-free rotation vector log(q̂* q_meas), or that plus the 2π the
    public code's unwrapped Euler yaw difference carries across ±π (S_Solve.m 34: the code's quirk, not a
    recommendation)."""

    ROTATION_VECTOR = "rotation_vector"
    PAPER_CODE_UNWRAPPED_YAW = "paper_code_unwrapped_yaw"
