"""Catch-up of a real-time estimator that fell behind: every pending step in one compiled call (ROS-free).

A real-time node that missed its wake-ups finds the samples of several steps pending at once. Working
through them one callback at a time makes a burst's lag permanent; instead the node fuses them all, in
stamp order, in one call over the batch (each step: predict with the command held over the previous
step, then the step's corrections — exactly :meth:`Estimator.predict` then :meth:`Estimator.fuse`,
kernel in :mod:`ea_estimator.ekf_batch`) and publishes the estimate of the newest step only.

:class:`StepBatch` holds the batch in arrays preallocated for ``capacity`` steps; the node fills it
with :meth:`StepBatch.add` and runs it with :meth:`StepBatch.run` (a full batch runs by itself).
"""

from __future__ import annotations

import numpy as np
from ea_model.sensor_suite import IMU_SIZE, POSE_SIZE, TWIST_SIZE
from ea_model.state import INPUT_DIM

from ea_estimator.ekf import Estimator
from ea_estimator.ekf_batch import batch_kernel


class StepBatch:
    """Pending steps of one estimator, run in one kernel call (see the module docstring)."""

    def __init__(self, estimator: Estimator, capacity: int = 256) -> None:
        self.estimator = estimator
        self.capacity = capacity
        self.commands = np.zeros((capacity, INPUT_DIM))
        self.predicts = np.zeros(capacity, dtype=np.bool_)
        self.imu = np.zeros((capacity, IMU_SIZE))
        self.has_imu = np.zeros(capacity, dtype=np.bool_)
        self.position = np.zeros((capacity, POSE_SIZE))
        self.has_position = np.zeros(capacity, dtype=np.bool_)
        self.velocity = np.zeros((capacity, TWIST_SIZE))
        self.has_velocity = np.zeros(capacity, dtype=np.bool_)
        self.count = 0
        self.kernel_calls = 0

    def add(self, command: np.ndarray | None, imu: np.ndarray | None, position: np.ndarray | None,
            velocity: np.ndarray | None) -> None:
        """One step: predict first with ``command`` (None: the filter is already at the step), then fuse its
        samples (None = not at this step). A filter whose fusion is more than its kernel (a paper_code option,
        ``Estimator.fuses_in_kernel`` false) is stepped here at once, one step at a time."""
        if not self.estimator.fuses_in_kernel:
            if command is not None:
                self.estimator.predict(command)
            self.estimator.fuse(imu, position, velocity)
            return
        if self.count == self.capacity:
            self.run()
        j = self.count
        self.predicts[j] = command is not None
        if command is not None:
            self.commands[j] = command
        for values, rows, flags in ((imu, self.imu, self.has_imu), (position, self.position, self.has_position),
                                    (velocity, self.velocity, self.has_velocity)):
            flags[j] = values is not None
            if values is not None:
                rows[j] = values
        self.count = j + 1

    def run(self) -> None:
        """Every step added since the last run, in one kernel call."""
        if self.count == 0:
            return
        e, p = self.estimator, self.estimator.params
        e.step_index += batch_kernel(
            e.x, e.covariance, e.u_act, self.commands, self.predicts, self.imu, self.has_imu, self.position,
            self.has_position, self.velocity, self.has_velocity, self.count, e.dt, p.packed, p.allocation,
            p.allocation_inverse, e._process_variances, e._continuous_jacobian, e.gate, e.stats, e.last_nis, e._work)
        self.count = 0
        self.kernel_calls += 1
