"""The lockstep protocol written once (ea_ros.lockstep), without ROS: buffering by stamp, complete steps, the done
manifest, and what real time changes (LOSSY and HELD inputs, BATCH and NEWEST catch-up, the paced node).

The nodes of the graph only declare their inputs, what a step needs and their step function; these tests drive
the same Lockstep with a fake wire and a fake wall clock, so every rule is checked deterministically.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from ea_ros.lockstep import CatchUp, Lockstep, Need, Policy, StampedInput
from ea_ros.protocol import Manifest, encode_manifest, layouts, stamp_of_step
from ea_ros.validation import MessageGuard

DT = 0.001
WIRE = layouts()
WRENCH = np.array([0.0, 0.0, 9.81, 0.1, -0.2, 0.3])


def _input(name: str = "cmd", guard: MessageGuard | None = None, **options: object) -> StampedInput:
    return StampedInput(name, WIRE[name], DT, guard or MessageGuard(), **options)  # type: ignore[arg-type]


class Recorder:
    """A step function that records (k, last) and can stop the flight at a given step."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.calls: list[tuple[int, int]] = []
        self.stop_at = stop_at

    def __call__(self, k: int, last: int) -> str:
        self.calls.append((k, last))
        return "diverged" if k == self.stop_at else ""


def _lockstep(needs: Callable[[int], list[Need]], step: Recorder, *, real_time: bool = False, end: int = 10,
              **options: object) -> Lockstep:
    lockstep = Lockstep("ea_test", MessageGuard(), dt=DT, real_time=real_time, step=step, needs=needs, end=end,
                        **options)  # type: ignore[arg-type]
    lockstep.start()
    return lockstep


# ------------------------------------------------------------------------------------ inputs


def test_admission_by_stamp_duplicates_future_and_stale() -> None:
    guard = MessageGuard()
    stale: list[int] = []
    cmd = _input(guard=guard, slack=2, stale=lambda k, _v: stale.append(k))
    assert cmd.offer(0, WRENCH) and cmd.offer(2, WRENCH)
    assert not cmd.offer(2, WRENCH)  # buffered already: a duplicate
    assert not cmd.offer(3, WRENCH)  # more than the slack above the floor (0): from the future, dropped
    assert guard.duplicates["cmd"] == 1 and guard.dropped[("cmd", "header.stamp")] == 1
    np.testing.assert_array_equal(cmd.take(0), WRENCH)
    assert cmd.floor == 1 and cmd.take_optional(1) is None and cmd.floor == 2
    assert not cmd.offer(1, WRENCH) and stale == [1]  # older than the step wanted next: the stale handler's
    assert cmd.offer(4, WRENCH)  # the floor moved: within the slack now
    real_time = _input(slack=2, real_time=True)
    assert real_time.offer(10**6, WRENCH)  # real time: any step ahead


def test_every_watermark_and_zero_order_hold() -> None:
    odom = _input("odom", every=10)
    assert not odom.offer(5, np.zeros(85)) and odom.offer(10, np.zeros(85))  # between control instants: ignored
    clock = _input("clock", watermark=True)
    assert clock.offer(7, np.zeros(0)) and clock.has(3) and clock.has(7) and not clock.has(8) and len(clock) == 0
    assert not clock.offer(5, np.zeros(0))  # older than the newest: nothing new
    cmd = _input()
    assert cmd.at(3) is None
    for k in (0, 2, 5):
        cmd.offer(k, WRENCH * (k + 1))
    np.testing.assert_array_equal(cmd.at(3), WRENCH * 3)  # the newest at or before 3, held
    np.testing.assert_array_equal(cmd.at(4), WRENCH * 3)
    assert [a.step for a in cmd.take_upto(9)] == [5] and cmd.held_step == 5 and cmd.floor == 6


def test_receive_decodes_validates_and_drops_with_a_reason() -> None:
    guard = MessageGuard()
    cmd = _input(guard=guard, kind="wrench")
    layout = WIRE["cmd"]
    assert cmd.receive(layout.encode(stamp_of_step(3, DT), WRENCH)) and cmd.has(3)
    assert not cmd.receive(layout.encode(stamp_of_step(4, DT) + 1, WRENCH))  # off the dt grid
    assert not cmd.receive(layout.encode(stamp_of_step(4, DT), WRENCH * np.nan))  # not finite
    assert not cmd.receive(b"\x00\x01\x00\x00")  # not a wrench payload
    assert sum(guard.dropped.values()) == 3 and guard.accepted["cmd"] == 1


def test_a_lost_message_is_one_older_than_the_newest() -> None:
    imu = _input("imu")
    imu.offer(4, np.zeros(37))
    assert imu.lost(3) and not imu.lost(4) and not imu.lost(5)


# ------------------------------------------------------------------------------------ lockstep


def test_lockstep_runs_each_complete_step_in_order_until_the_manifest() -> None:
    odom, refs = _input("odom"), _input("reference")
    step = Recorder()

    def needs(k: int) -> list[Need]:
        return [(odom, k), (refs, k)]

    lockstep = _lockstep(needs, step, stride=2)
    for k in (0, 2, 4):
        refs.offer(k, np.zeros(19))
    odom.offer(2, np.zeros(85))
    lockstep.poke()
    assert step.calls == []  # step 0 still lacks odom(0): nothing runs out of order
    assert "odom(step 0); suspect ea_estimator" in lockstep.waiting_for()
    odom.offer(0, np.zeros(85))
    lockstep.poke()
    assert step.calls == [(0, 0), (2, 2)] and lockstep.k == 4 and not lockstep.finished()
    lockstep.on_manifest(encode_manifest(Manifest(steps=3), DT))
    assert lockstep.finished() and lockstep.limit == 3  # the flight ended after 3 steps: step 4 never runs
    lockstep.on_manifest(b"junk")
    assert lockstep.guard.dropped  # a bad sim/step payload is dropped, counted


def test_lockstep_waits_for_lossy_and_held_inputs_too() -> None:
    imu, cmd = _input("imu", policy=Policy.LOSSY), _input(policy=Policy.HELD)
    step = Recorder()
    lockstep = _lockstep(lambda k: [(cmd, k - 1), (imu, k)] if k else [(imu, k)], step)
    imu.offer(1, np.zeros(37))
    lockstep.poke()
    assert step.calls == []  # imu(0) may still come (KEEP_ALL loses nothing)
    imu.offer(0, np.zeros(37))
    lockstep.poke()
    assert step.calls == [(0, 0)]  # step 1 waits for cmd(0)
    cmd.offer(0, WRENCH)
    lockstep.poke()
    assert step.calls == [(0, 0), (1, 1)] and lockstep.lost == 0


def test_a_stop_reason_ends_the_flight_after_the_step() -> None:
    step = Recorder(stop_at=3)
    lockstep = _lockstep(lambda k: [], step, follows_manifest=False)
    assert step.calls == [(0, 0), (1, 1), (2, 2), (3, 3)]
    assert lockstep.finished() and lockstep.k == 4 and lockstep.stop_reason == "diverged"


# ------------------------------------------------------------------------------------ real time


def test_real_time_advances_once_per_backlog() -> None:
    imu = _input("imu", policy=Policy.LOSSY)
    step = Recorder()
    lockstep = _lockstep(lambda k: [(imu, k)], step, real_time=True, catch_up=CatchUp.BATCH)
    for k in range(5):
        imu.offer(k, np.zeros(37))
        lockstep.poke()  # a wake node's callback: buffered, not yet advanced
    assert step.calls == []
    lockstep.advance_if_requested()  # the backlog is taken: one advance over it, the batch's last step told
    assert step.calls == [(k, 4) for k in range(5)] and lockstep.batches == 1 and lockstep.largest_batch == 5


def test_real_time_lossy_samples_are_counted_not_waited_for_and_held_ones_never_waited() -> None:
    imu, position, cmd = _input("imu", policy=Policy.LOSSY), _input("position", policy=Policy.LOSSY), _input(
        policy=Policy.HELD)
    step = Recorder()
    lockstep = _lockstep(lambda k: [(cmd, k - 1), (imu, k), (position, k)], step, real_time=True,
                         catch_up=CatchUp.BATCH)
    imu.offer(0, np.zeros(37))
    imu.offer(2, np.zeros(37))  # imu(1) was lost by the queue
    position.offer(0, np.zeros(43))
    position.offer(1, np.zeros(43))
    lockstep.poke()
    lockstep.advance_if_requested()
    # step 2 waits for position(2), which may still come; the missing imu(1) and every cmd are not waited for
    assert step.calls == [(0, 1), (1, 1)] and lockstep.lost == 1
    assert "position(step 2); suspect ea_sim" in lockstep.waiting_for()


def test_real_time_newest_skips_to_the_newest_complete_step_and_counts_the_rest() -> None:
    odom, refs = _input("odom", every=10), _input("reference")
    step = Recorder()
    lockstep = _lockstep(lambda k: [(odom, k), (refs, k)], step, real_time=True, catch_up=CatchUp.NEWEST,
                         end=100, stride=10)
    for k in (0, 10, 20, 30, 50):  # reference(40) is not in yet
        refs.offer(k, np.zeros(19))
    for k in (0, 10, 20, 30, 40):  # the newest odom has no reference yet: (30, 30) is the newest complete pair
        odom.offer(k, np.zeros(85))
    lockstep.poke()
    lockstep.advance_if_requested()
    assert step.calls == [(30, 30)] and lockstep.skipped == 3 and lockstep.k == 40
    assert not odom.has(20) and odom.has(40) and odom.floor >= 30  # what was skipped is forgotten
    assert not odom.offer(10, np.zeros(85))  # ... and a late copy of it is a duplicate


def test_lockstep_never_skips() -> None:
    odom = _input("odom")
    step = Recorder()
    lockstep = _lockstep(lambda k: [(odom, k)], step, catch_up=CatchUp.NEWEST, end=3)
    for k in (2, 1, 0):
        odom.offer(k, np.zeros(85))
        lockstep.poke()
    assert step.calls == [(0, 0), (1, 1), (2, 2)] and lockstep.skipped == 0


# ------------------------------------------------------------------------------------ serving


class FakeWire:
    """A middleware whose messages arrive at given wall times (on poll or spin) on a fake clock."""

    def __init__(self, arrivals: list[tuple[float, Callable[[], None]]]) -> None:
        self.now = 0.0
        self.arrivals = sorted(arrivals, key=lambda item: item[0])
        self.matched = False

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds

    def wait_for_subscribers(self) -> None:
        self.matched = True

    def poll(self) -> int:
        due = [item for item in self.arrivals if item[0] <= self.now]
        self.arrivals = self.arrivals[len(due):]
        for _t, deliver in due:
            deliver()
        return len(due)

    def spin(self, timeout_s: float) -> None:
        if not self.poll():
            self.now += max(timeout_s, 1e-4)


def test_paced_node_waits_for_its_first_step_then_runs_on_the_wall_clock() -> None:
    cmd = _input(policy=Policy.HELD)
    # cmd(0) only once every node started; cmd(2) after step 2 ran (t_3 due at 0.503 s): held from step 3 on
    cmd_times = {0: 0.5, 2: 0.5 + 0.0035}
    ran: list[tuple[int, float, float | None]] = []
    wire = FakeWire([(t, lambda k=k: cmd.offer(k, WRENCH * (k + 1))) for k, t in cmd_times.items()])
    lockstep: Lockstep

    def step(k: int, _last: int) -> str:
        held = cmd.at(k)
        ran.append((k, wire.now, None if held is None else float(held[2])))
        return ""

    def needs(k: int) -> list[Need]:
        return [(cmd, k)] if k % 2 == 0 else []

    lockstep = Lockstep("ea_sim", MessageGuard(), dt=DT, real_time=True, step=step, needs=needs, end=5,
                        follows_manifest=False, paced=True, clock=wire.clock, sleep=wire.sleep)
    lockstep.serve(wire)
    assert wire.matched and lockstep.finished() and [k for k, _t, _u in ran] == [0, 1, 2, 3, 4]
    start = lockstep.flight_start_s
    assert start == pytest.approx(0.5, abs=1e-3)  # the wall clock starts once step 0's inputs are in
    for k, t, _u in ran:  # step k runs once t_{k+1} is due, never earlier
        assert lockstep.due_s(k + 1) <= t < lockstep.due_s(k + 1) + 1e-3
    assert [u for _k, _t, u in ran] == [9.81, 9.81, 9.81, 3 * 9.81, 3 * 9.81]  # zero-order hold, never waited


def test_a_step_timeout_names_what_is_missing_and_whom_it_suspects() -> None:
    odom, refs, cmd = _input("odom"), _input("reference"), _input()
    wire = FakeWire([(0.0, lambda: odom.offer(0, np.zeros(85))), (0.0, lambda: refs.offer(0, np.zeros(19)))])
    lockstep = Lockstep("ea_sim", MessageGuard(), dt=DT, real_time=False, step=Recorder(),
                        needs=lambda k: [(odom, k), (refs, k), (cmd, k)], end=5, follows_manifest=False,
                        step_timeout_s=2.0, startup_timeout_s=5.0, clock=wire.clock, sleep=wire.sleep)
    with pytest.raises(RuntimeError) as failure:
        lockstep.serve(wire)
    message = str(failure.value)
    # before the first step the start-up timeout applies (the others may still load their kernels)
    assert message.startswith("ea_sim: timeout after 5 s at t = 0.000 s waiting for cmd(step 0)"), message
    assert message.endswith("suspect ea_controller"), message
    assert 5.0 < wire.now < 5.2


def test_a_follower_waiting_on_the_sims_first_step_gets_the_start_up_timeout() -> None:
    """The estimator's case: the samples of t_0 let it run steps 0..9, then it needs imu(10), which comes only
    after the sim's first step, which waits for every node's first command (kernels loading under load). That
    wait gets the start-up timeout; once an input stamped after t_0 arrives the step timeout applies, from then."""
    imu = _input("imu", every=10)
    lockstep: Lockstep

    def deliver(k: int) -> None:
        if imu.offer(k, np.zeros(10)):
            lockstep.poke(k)

    wire = FakeWire([(0.0, lambda: deliver(0)), (4.0, lambda: deliver(10))])
    step = Recorder()
    lockstep = Lockstep("ea_estimator", MessageGuard(), dt=DT, real_time=False, step=step,
                        needs=lambda k: [(imu, k)] if k % 10 == 0 else [], end=30,
                        step_timeout_s=2.0, startup_timeout_s=5.0, clock=wire.clock, sleep=wire.sleep)
    with pytest.raises(RuntimeError) as failure:
        lockstep.serve(wire)
    # steps 0..19 ran (imu(10) came 4 s in: past the step timeout, inside the start-up one); imu(20) never came
    assert [k for k, _ in step.calls] == list(range(20)) and lockstep.under_way
    message = str(failure.value)
    assert message.startswith("ea_estimator: timeout after 2 s at t = 0.020 s waiting for imu(step 20)"), message
    assert 6.0 < wire.now < 6.2  # the step timeout counted from imu(10), not from the start
