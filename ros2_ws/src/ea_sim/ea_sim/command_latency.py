"""Real-time command latency of the control instants (ROS-free): late, skipped, largest and 99th-percentile lag.

In real time the sim holds the newest command it has (zero-order hold) and a controller that fell behind
computes a command only for its newest estimate, so a control instant t_j may never get a command of
its own. What matters for the flight is *how old the information acting on the vehicle is*: the lag of
control instant j is the wall time from t_j being due until the sim first holds a command stamped at or
after t_j (the first command that carries information at least as new as t_j). Instant j is *late* when
that lag exceeds one control period (its command did not arrive before the next control instant), and
*skipped* when no command stamped exactly t_j ever arrived (the controller jumped over it; counted once
a newer command covered it, or at the end). An instant still uncovered when the flight ends gets the lag
up to the end (a lower bound) and counts as late and skipped.

State lives in arrays preallocated for every control instant of the flight; pending instants are a
contiguous range (instants come due in order and a command covers every pending one up to its stamp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LatencySummary:
    """Real-time figures of a flight (or of the flight so far)."""

    control_steps: int  # control instants that came due
    late_steps: int  # instants whose lag exceeded one control period (or still uncovered past it)
    skipped_control_steps: int  # instants for which no command of their own stamp arrived
    max_lag_s: float  # largest lag [s] (0 before the first)
    p99_lag_s: float  # 99th percentile of the lags of the covered instants [s] (0 before the first)


class CommandLatency:
    """Lag accounting of one real-time flight; see the module docstring.

    ``period_s`` is the control period (the deadline after an instant's due time); ``capacity`` the
    number of control instants of the flight.
    """

    def __init__(self, capacity: int, period_s: float) -> None:
        if capacity < 1 or not period_s > 0.0:
            raise ValueError(f"CommandLatency: capacity {capacity} must be >= 1 and period_s {period_s} > 0")
        self.period_s = float(period_s)
        self._steps = np.zeros(capacity, dtype=np.int64)  # stamp step of each instant, in due order
        self._due = np.zeros(capacity)  # wall time each instant came due
        self._lag = np.zeros(capacity)  # lag once covered
        self._own = np.zeros(capacity, dtype=bool)  # a command of exactly this stamp arrived
        self._issued = 0  # instants that came due
        self._covered = 0  # instants [0, covered) have a command at least as new
        self._late_covered = 0
        self._early: dict[int, float] = {}  # commands stamped for instants not yet due: stamp -> arrival

    def instant(self, step: int, due_s: float) -> None:
        """Control instant ``step`` came due at wall time ``due_s`` (call in step order)."""
        if self._issued == len(self._steps):
            raise ValueError(f"CommandLatency: more than the {len(self._steps)} control instants planned")
        if self._issued and step <= self._steps[self._issued - 1]:
            raise ValueError(f"CommandLatency: instant {step} after instant {self._steps[self._issued - 1]}")
        i = self._issued
        self._steps[i] = step
        self._due[i] = due_s
        self._issued += 1
        early = [(stamp, arrival) for stamp, arrival in self._early.items() if stamp >= step]
        if early:  # a command at least as new came before the instant was due (an estimate predicted ahead)
            self._own[i] = step in self._early
            self._lag[i] = min(arrival for _stamp, arrival in early) - due_s  # ≤ 0: on time
            self._covered = i + 1
        for stamp in [stamp for stamp in self._early if stamp <= step]:
            del self._early[stamp]

    def command(self, stamp_step: int, arrival_s: float) -> None:
        """A command stamped ``stamp_step`` arrived at wall time ``arrival_s``: it covers every pending instant up
        to its stamp (their lag ends now). One stamped for an instant not yet due (the estimator may publish
        an estimate ahead when that step has no sample of its own) is kept until the instant comes due: it
        covers it on time."""
        if self._issued == 0 or stamp_step > self._steps[self._issued - 1]:
            self._early.setdefault(stamp_step, arrival_s)
        index = int(np.searchsorted(self._steps[:self._issued], stamp_step, side="left"))
        if index < self._issued and self._steps[index] == stamp_step:
            self._own[index] = True
        end = int(np.searchsorted(self._steps[:self._issued], stamp_step, side="right"))
        for i in range(self._covered, end):
            lag = arrival_s - self._due[i]
            self._lag[i] = lag
            if lag > self.period_s:
                self._late_covered += 1
        self._covered = max(self._covered, end)

    def finish(self, end_s: float) -> None:
        """The flight ended at wall time ``end_s``: every instant still uncovered gets the lag up to now."""
        for i in range(self._covered, self._issued):
            self._lag[i] = max(end_s - self._due[i], self.period_s + 1e-9)  # never came: late by definition
            self._late_covered += 1
        self._covered = self._issued

    def trace(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per covered instant, in due order: (stamp step, due wall time [s], lag [s], had its own command)."""
        n = self._covered
        return self._steps[:n].copy(), self._due[:n].copy(), self._lag[:n].copy(), self._own[:n].copy()

    def write_trace(self, path: str) -> None:
        """The trace as CSV (``step,due_s,lag_s,own``; due_s on the host's monotonic clock, as time.monotonic)."""
        steps, due, lag, own = self.trace()
        with open(path, "w") as handle:
            handle.write("step,due_s,lag_s,own\n")
            for row in zip(steps, due, lag, own, strict=True):
                handle.write(f"{int(row[0])},{float(row[1])!r},{float(row[2])!r},{int(row[3])}\n")

    def summary(self, now_s: float | None = None) -> LatencySummary:
        """The figures so far; with ``now_s``, pending instants already past their deadline count as late."""
        late = self._late_covered
        if now_s is not None:
            late += int(np.count_nonzero(self._due[self._covered:self._issued] + self.period_s < now_s))
        lags = self._lag[:self._covered]
        return LatencySummary(
            control_steps=self._issued, late_steps=late,
            skipped_control_steps=int(self._covered - np.count_nonzero(self._own[:self._covered])),
            max_lag_s=float(lags.max()) if len(lags) else 0.0,
            p99_lag_s=float(np.percentile(lags, 99.0)) if len(lags) else 0.0)
