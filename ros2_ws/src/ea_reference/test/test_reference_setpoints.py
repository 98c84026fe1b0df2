"""The setpoint vectors the controller reads: SetpointTable (blocks) against Reference.at, and order independence.

``SetpointTable.at(k)`` is what /reference carries and what the ROS-free loop hands the controller; it
is evaluated vectorized in blocks aligned to k = 0. It must equal the scalar ``Reference.at(k dt)``
(to rounding) and must not depend on the order in which steps are asked for (bit for bit), else the
graph and the loop would fly different references.
"""

from __future__ import annotations

import numpy as np
import pytest
from ea_model.params import VehicleParams
from ea_model.reference_state import reference_from_setpoint, setpoint_quaternions, setpoint_state12
from ea_model.rotations import quat_to_rotmat
from ea_reference import ReferenceConfig, make_reference
from ea_reference.config import ReferenceKind, ReferenceStart
from ea_reference.reference import SETPOINT_BLOCK_STEPS, Reference, SetpointTable, setpoint_vectors

PARAMS = VehicleParams()
DT = 1e-3
CONFIGS = {
    "lemniscate": ReferenceConfig(period_s=10.0, amplitude=(5.0, 2.5, 2.5)),
    "from_hover": ReferenceConfig(period_s=8.0, amplitude=(5.0, 2.0, 0.75), start=ReferenceStart.FROM_HOVER,
                                  ramp_duration_s=1.5),
    "lateral_step": ReferenceConfig(kind=ReferenceKind.LATERAL_STEP, step_velocity_mps=5.0, step_start_s=1.0,
                                    step_duration_s=1.0, step_rise_s=0.5),
    "hover": ReferenceConfig(kind=ReferenceKind.HOVER, center=(1.0, -2.0, 3.0)),
}
STEPS = 3 * SETPOINT_BLOCK_STEPS + 17  # four blocks, the last one partly


@pytest.fixture(params=sorted(CONFIGS), name="reference")
def _reference(request: pytest.FixtureRequest) -> Reference:
    return make_reference(CONFIGS[request.param], PARAMS)


def test_table_equals_the_scalar_reference(reference: Reference) -> None:
    table = SetpointTable(reference, DT)
    for k in range(0, STEPS, 7):
        expected = reference.at(k * DT).setpoint()
        np.testing.assert_allclose(table.at(k), expected, rtol=0.0, atol=1e-12, err_msg=f"step {k}")


def test_table_is_independent_of_the_order_of_the_steps(reference: Reference) -> None:
    ascending = SetpointTable(reference, DT)
    forward = np.array([ascending.at(k).copy() for k in range(STEPS)])
    rng = np.random.default_rng(3)
    # backwards, interleaved, and random jumps between blocks (each jump re-evaluates a block)
    for order in (np.arange(STEPS)[::-1], np.concatenate([np.arange(0, STEPS, 2), np.arange(1, STEPS, 2)]),
                  rng.choice(STEPS, size=200, replace=False)):
        table = SetpointTable(reference, DT)
        for k in order:
            np.testing.assert_array_equal(table.at(int(k)), forward[k], err_msg=f"step {k}")  # bit for bit
    # a fresh table per step (a node restarted mid-flight) gives the same rows too
    for k in (0, SETPOINT_BLOCK_STEPS - 1, SETPOINT_BLOCK_STEPS, STEPS - 1):
        np.testing.assert_array_equal(SetpointTable(reference, DT).at(k), forward[k])


def test_setpoint_vector_layout_round_trips_the_reference(reference: Reference) -> None:
    """What the controller rebuilds from a setpoint (reference_from_setpoint) is the reference."""
    samples = reference.sample(np.arange(0, STEPS, 97) * DT)
    vectors = setpoint_vectors(samples)
    quaternions = setpoint_quaternions(vectors)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-15)
    assert np.all(quaternions[:, 0] >= 0.0)  # one sign convention for every consumer
    states = setpoint_state12(vectors)
    for i in range(len(samples)):
        state = samples.state(i)
        rebuilt = reference_from_setpoint(state.time, vectors[i], PARAMS)
        np.testing.assert_allclose(quat_to_rotmat(quaternions[i]), state.rotation, atol=1e-12)
        for name in ("position", "velocity", "acceleration", "body_velocity", "body_rates",
                     "body_angular_acceleration", "rotation"):
            np.testing.assert_allclose(getattr(rebuilt, name), getattr(state, name), rtol=0.0, atol=1e-12,
                                       err_msg=name)
        assert rebuilt.thrust == pytest.approx(state.thrust, rel=1e-12)
        np.testing.assert_allclose(states[i], state.state12(), rtol=0.0, atol=1e-12)
