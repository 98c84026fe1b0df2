"""The lockstep protocol of the flight graph, written once (ROS-free): inputs by stamp, complete steps, the done
manifest, and what real time changes.

Every node of the graph runs the same protocol; a node only declares it. Each subscribed topic is a
:class:`StampedInput`: a received payload is decoded with the topic's layout, its stamp put on the step grid,
validated (``ea_ros.validation``) and admitted by stamp (a duplicate is ignored, a message from too far ahead
dropped, both counted by the node's MessageGuard), then buffered under its step. The node tells its
:class:`Lockstep` which inputs at which stamps its step k needs (``needs(k)``) and gives it the step function;
:meth:`Lockstep.advance` runs, in order, every step whose inputs are all in. A node that follows the sim ends
once the sim's done manifest (``sim/step``) says how many steps the flight had and every one of them is done;
the sim, which publishes the manifest, ends after its last step or at a stop reason of its step function.

Lockstep (``real_time`` false): every step waits for every input it needs, so the graph computes exactly what
the ROS-free loop computes (graph ≡ core). Real time: nobody waits for information that is stale already.

* An input is declared with its real-time :class:`Policy`: ``WAIT`` (waited for, as in lockstep), ``LOSSY``
  (waited for unless a newer message of the topic arrived: the KEEP_LAST queue lost it; the step goes on
  without it and ``lost`` counts it) or ``HELD`` (never waited for: the step uses what it has, e.g. the
  newest command by :meth:`StampedInput.at`).
* ``catch_up`` says what a node that fell behind does with the steps it finds complete: ``EACH`` works
  through them in turn, ``BATCH`` runs them all at once and tells the step function the batch's last step
  (the estimator fuses them in one kernel call and publishes only its newest estimate), ``NEWEST`` runs only
  the newest complete step and counts the ones it jumps over as ``skipped`` (the controller commands only
  its newest (odom, reference) pair). In lockstep every node works through each step in turn.
* A *wake* node (woken by the executor at a message) first takes every pending message of every input, then
  advances once over the whole backlog (:meth:`Lockstep.poke` only requests the advance; the subscription
  callback runs :meth:`Lockstep.advance_if_requested` after the backlog, ``ea_ros.node_support``). A *paced*
  node (the sim, which paces the flight) waits for the inputs of its first step as in lockstep, then runs
  step k once t_{k+1} is due on the wall clock, polling its inputs meanwhile (:meth:`Lockstep.serve`).

The middleware is behind :class:`Wire` (``ea_ros.node_support.FlightNode`` implements it with rclpy), so the
whole protocol (buffering, completeness, catch-up, pacing, timeouts) runs and is tested without ROS.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from enum import StrEnum
from typing import NamedTuple, Protocol

import numpy as np
from ea_bag.codec import FixedLayout
from ea_bag.errors import PayloadLayoutError

from ea_ros.protocol import Manifest, decode_manifest, step_of_stamp
from ea_ros.topics import BY_NAME, SIM_STEP
from ea_ros.validation import MessageGuard, validate

REAL_TIME_POLL_S = 0.0001
"""Real time: how long a polling node whose inputs are all taken sleeps before it polls them again [s]."""

FLUSH_STEPS = 100
"""Real time, paced node: its executor (parameter services; its inputs are polled) is served every this many steps."""

UNLIMITED = 2**62
"""Real time: how far ahead of the step it wants next an input's message may be (any step of any flight)."""


class Policy(StrEnum):
    """What a step that needs an input does in real time when the input's message is not there (see the module
    docstring); in lockstep every needed input is waited for."""

    WAIT = "wait"
    LOSSY = "lossy"
    HELD = "held"


class CatchUp(StrEnum):
    """What a real-time node that fell behind does with the steps it finds complete (see the module docstring)."""

    EACH = "each"
    BATCH = "batch"
    NEWEST = "newest"


class Arrival(NamedTuple):
    """One buffered message: its step, its float vector (the topic's layout) and its wall arrival time [s]."""

    step: int
    values: np.ndarray
    arrived_s: float


StaleHandler = Callable[[int, np.ndarray], None]
"""Called with (k, values) for a message stamped before the step its input wants next (a delayed sample)."""


class StampedInput:
    """The messages of one subscribed topic, by step (see the module docstring).

    ``floor`` is the oldest step the input still wants: a message below it (or already buffered) is a
    duplicate, ignored and counted; ``stale``, if given, gets such older messages instead (the estimator counts
    a delayed sample). ``slack``: in lockstep a message more than this many steps above the floor is
    dropped as from the future (counted, warned); in real time any step is admitted. ``every``: only stamps
    that are a multiple of it are of interest (others are ignored silently, e.g. odom between control
    instants). A ``watermark`` input keeps only its newest stamp (the clock): step j is there once a message
    stamped j or later arrived.
    """

    def __init__(self, name: str, layout: FixedLayout, dt: float, guard: MessageGuard, *, kind: str | None = None,
                 slack: int = UNLIMITED, every: int = 1, policy: Policy = Policy.WAIT, watermark: bool = False,
                 stale: StaleHandler | None = None, real_time: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self.layout = layout
        self.dt = dt
        self.guard = guard
        self.kind = kind
        self.slack = UNLIMITED if real_time else slack
        self.every = every
        self.policy = policy
        self.watermark = watermark
        self.stale = stale
        self.clock = clock
        self.floor = 0
        self.newest = -1  # newest step admitted
        self.held: np.ndarray | None = None  # the newest message taken by take_upto/at (zero-order hold)
        self.held_step = -1
        self._buffer: dict[int, tuple[np.ndarray, float]] = {}

    # ------------------------------------------------------------------ receiving

    def receive(self, payload: bytes) -> bool:
        """Decode, place on the grid, validate and admit one payload; True if it was buffered (a new message)."""
        guard = self.guard
        try:
            stamp, values = self.layout.decode(payload)
        except PayloadLayoutError as err:
            guard.drop(self.name, str(err).split(": ", 1)[-1])
            return False
        try:
            k = step_of_stamp(stamp, self.dt)
        except ValueError as err:
            guard.drop(self.name, str(err))
            return False
        if self.kind is not None:
            reason = validate(self.kind, values, self.layout.field_names)
            if reason:
                guard.drop(self.name, reason)
                return False
        return self.offer(k, values)

    def offer(self, k: int, values: np.ndarray) -> bool:
        """Admit a valid message of step k (see the class docstring); True if it was buffered."""
        if k % self.every:
            return False
        stale = self.stale is not None
        if not self.guard.admit(self.name, k, self.floor, self.has, self.slack, stale_ok=stale):
            return False
        if k < self.floor:  # admitted as stale: the caller counts it, it is not buffered
            assert self.stale is not None
            self.stale(k, values)
            return False
        self.newest = max(self.newest, k)
        if not self.watermark:
            self._buffer[k] = (values, self.clock())
        return True

    # ------------------------------------------------------------------ what is there

    def has(self, k: int) -> bool:
        """Whether step k is there: its message is buffered (a watermark input: a message of k or later arrived)."""
        return self.newest >= k if self.watermark else k in self._buffer

    def lost(self, k: int) -> bool:
        """Whether the message of step k will never come: absent while a newer one arrived (each topic arrives in
        stamp order; a reader far behind loses the oldest samples of a KEEP_LAST queue)."""
        return not self.has(k) and self.newest > k

    def __len__(self) -> int:
        return len(self._buffer)

    # ------------------------------------------------------------------ taking

    def take(self, k: int) -> np.ndarray:
        """The message of step k, removed (KeyError if it is not there: the caller declared it needed)."""
        values = self._buffer.pop(k)[0]
        self.floor = max(self.floor, k + 1)
        return values

    def take_optional(self, k: int) -> np.ndarray | None:
        """The message of step k if there is one (None otherwise); step k is done for this input either way."""
        entry = self._buffer.pop(k, None)
        self.floor = max(self.floor, k + 1)
        return None if entry is None else entry[0]

    def take_upto(self, k: int) -> list[Arrival]:
        """Every buffered message stamped k or earlier, in stamp order, removed; the newest of them is held."""
        steps = sorted(j for j in self._buffer if j <= k)
        taken = [Arrival(j, *self._buffer.pop(j)) for j in steps]
        if taken:
            newest = taken[-1]
            if newest.step > self.held_step:
                self.held, self.held_step = newest.values, newest.step
            self.floor = max(self.floor, newest.step + 1)
        return taken

    def at(self, k: int) -> np.ndarray | None:
        """The message in force at step k: the one of step k, else the newest before it (zero-order hold; None
        before the first). In lockstep a needed input holds exactly the message of step k."""
        self.take_upto(k)
        return self.held

    def discard_before(self, k: int) -> None:
        """Forget every message stamped before k and want none of them any more (a real-time node skipped them)."""
        for j in [j for j in self._buffer if j < k]:
            del self._buffer[j]
        self.floor = max(self.floor, k)


Need = tuple[StampedInput, int]
"""(input, step): a step needs the message of ``step`` on ``input``."""

Needs = Callable[[int], Iterable[Need]]
"""What step k needs, upstream first (the first one missing names the node a timeout suspects)."""

StepFunction = Callable[[int, int], str]
"""``step(k, last)``: do step k, ``last`` being the last step of the batch it is in (k itself but in a real-time
BATCH catch-up); returns a stop reason ('' = go on; only the sim stops a flight)."""


class Wire(Protocol):
    """What the protocol needs of a node's middleware (``ea_ros.node_support.FlightNode`` provides it)."""

    def wait_for_subscribers(self) -> None:
        """Block until every publisher has the subscribers the graph expects (RuntimeError at the start-up timeout)."""

    def spin(self, timeout_s: float) -> None:
        """Serve the executor once (callbacks, services), waiting at most ``timeout_s``."""

    def poll(self) -> int:
        """Take every pending message of every input directly (no executor); the number taken."""


def suspect(topic: str) -> str:
    """The node that publishes ``topic`` (ea_ros.topics), which a timeout waiting for it suspects."""
    entry = BY_NAME.get(topic)
    role = entry.publisher if entry is not None else None
    return f"ea_{role.value}" if role is not None else "?"


class Lockstep:
    """One node's side of the protocol: its cursor over the steps, the done manifest, catch-up, pacing, timeouts.

    ``step``/``needs`` are the node's step function and what its step k needs; steps run from 0 in strides of
    ``stride`` below ``end`` (the flight's steps; the done manifest may end the flight earlier).
    ``follows_manifest``: the node ends at the done manifest (every node but the sim and the replay, which
    publish it). ``paced``: real time on the wall clock (the sim; ``dt`` apart). ``on_start`` runs once every
    subscriber matched, before the first step (the sim publishes the samples of t_0). ``clock``/``sleep`` are
    the wall clock (tests pass fakes).

    Driven by the node's middleware: :meth:`serve` (the whole flight), :meth:`poke` (an input was buffered),
    :meth:`on_manifest` (a sim/step payload), :meth:`advance_if_requested` (real time: a backlog was taken).
    Read by the node: ``k`` (the next step), ``stop_reason``, ``done``, the real-time counts (``batches``,
    ``largest_batch``, ``skipped``, ``lost``) and :meth:`due_s`.
    """

    def __init__(self, name: str, guard: MessageGuard, *, dt: float, real_time: bool, step: StepFunction,
                 needs: Needs, end: int, stride: int = 1, catch_up: CatchUp = CatchUp.EACH,
                 follows_manifest: bool = True, paced: bool = False, on_start: Callable[[], None] | None = None,
                 step_timeout_s: float = 10.0, startup_timeout_s: float = 30.0, poll_s: float = REAL_TIME_POLL_S,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.name = name
        self.guard = guard
        self.dt = dt
        self.real_time = real_time
        self.step = step
        self.needs = needs
        self.end = end
        self.stride = stride
        self.catch_up = catch_up
        self.follows_manifest = follows_manifest
        self.paced = paced and real_time
        self.on_start = on_start
        self.step_timeout_s = step_timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.poll_s = poll_s
        self.clock = clock
        self.sleep = sleep
        self.k = 0  # next step
        self.done: Manifest | None = None  # the sim's done manifest, once received
        self.stop_reason = ""  # why the step function stopped the flight ('' = it did not)
        self.started = False
        self.steps_run = 0
        self.batches = 0  # real time: advances, each over every input pending at the time
        self.largest_batch = 0  # real time, BATCH: most steps run in one advance
        self.skipped = 0  # real time, NEWEST: steps jumped over
        self.lost = 0  # real time: LOSSY messages a step went on without
        self.flight_start_s = 0.0  # paced: wall time the samples of t_0 are due (the wall clock starts there)
        self.under_way = False  # the sim ran its first step (see check_timeout)
        self.last_progress = clock()
        self._requested = False

    # ------------------------------------------------------------------ state

    @property
    def limit(self) -> int:
        """The first step not to run: the flight's end, or the done manifest's step count if that is earlier."""
        return self.end if self.done is None else min(self.end, self.done.steps)

    def finished(self) -> bool:
        """Every step of the flight is done (for a follower: the done manifest came and every step up to it)."""
        return self.k >= self.limit and (self.done is not None or not self.follows_manifest)

    def missing(self, k: int, strict: bool = False) -> list[Need]:
        """What step k needs and does not have (``strict``: by the lockstep rules, whatever the mode)."""
        relaxed = self.real_time and not strict
        out = []
        for need in self.needs(k):
            source, j = need
            if source.has(j):
                continue
            if relaxed and (source.policy is Policy.HELD or (source.policy is Policy.LOSSY and source.lost(j))):
                continue
            out.append(need)
        return out

    def complete(self, k: int, strict: bool = False) -> bool:
        """Whether step k has every input it needs (see :meth:`missing`)."""
        return not self.missing(k, strict)

    def waiting_for(self) -> str:
        """What the node waits for, naming the node it suspects (for a timeout's message)."""
        if self.k < self.limit:
            missing = self.missing(self.k, strict=self.paced)
            if missing:
                text = ", ".join(f"{source.name}(step {j})" for source, j in missing)
                return f"{text}; suspect {suspect(missing[0][0].name)}"
        if self.follows_manifest and self.done is None:
            return f"{SIM_STEP.name} (the done manifest); suspect {suspect(SIM_STEP.name)}"
        return "nothing (every step is done)"

    # ------------------------------------------------------------------ inputs

    def on_manifest(self, payload: bytes) -> None:
        """A sim/step payload: the done manifest ends the flight after its step count (a bad payload is dropped)."""
        try:
            manifest = decode_manifest(payload)
        except PayloadLayoutError as err:
            self.guard.drop(SIM_STEP.name, str(err).split(": ", 1)[-1])
            return
        if manifest is not None:
            self.done = manifest
            self.poke(manifest.steps)

    def poke(self, step: int = 0) -> None:
        """An input of ``step`` was buffered: advance now (lockstep) or once the whole backlog is taken (real time)."""
        if step > 0 and not self.under_way:  # stamped after t_0: the sim ran its first step
            self._get_under_way()
        if self.k >= self.limit:  # only the manifest is missing: an input shows the flight goes on
            self.last_progress = self.clock()
        if self.real_time:
            self._requested = True
        else:
            self.advance()

    def advance_if_requested(self) -> None:
        """Real time: advance once over everything taken since the last advance (see :meth:`poke`)."""
        if self._requested and self.started:
            self._requested = False
            self.batches += 1
            self.advance()

    # ------------------------------------------------------------------ stepping

    def start(self) -> None:
        """Every subscriber matched: run ``on_start``, then every step already complete."""
        self.started = True
        if self.on_start is not None:
            self.on_start()
        self.advance()
        self.last_progress = self.clock()

    def advance(self) -> int:
        """Run every step that is complete now, by the mode's rules (see the module docstring); the number run."""
        if not self.started or self.paced:  # a paced node's steps run on the wall clock (serve)
            return 0
        before = self.steps_run
        if self.real_time and self.catch_up is CatchUp.NEWEST:
            self._skip_to_newest()
        if self.real_time and self.catch_up is CatchUp.BATCH:
            self._run_batch()
        else:
            while self.k < self.limit and self.complete(self.k):
                self._run(self.k, self.k)
        return self.steps_run - before

    def _run(self, k: int, last: int) -> None:
        if self.real_time:
            self.lost += sum(1 for source, j in self.needs(k) if source.policy is Policy.LOSSY and not source.has(j))
        reason = self.step(k, last)
        self.k = k + self.stride
        self.steps_run += 1
        self.last_progress = self.clock()
        if not self.follows_manifest and not self.under_way:  # the sim (or the replay): its first step is done
            self._get_under_way()
        if reason:
            self.stop_reason = reason
            self.end = self.k

    def _run_batch(self) -> None:
        """Real time, BATCH: every complete step from k on, the step function told the batch's last step."""
        first = self.k
        if first >= self.limit or not self.complete(first):
            return
        last = first
        while last + self.stride < self.limit and self.complete(last + self.stride):
            last += self.stride
        self.largest_batch = max(self.largest_batch, (last - first) // self.stride + 1)
        for k in range(first, last + 1, self.stride):
            self._run(k, last)
            if self.stop_reason:
                return

    def _skip_to_newest(self) -> None:
        """Real time, NEWEST: jump to the newest complete step, forgetting (and counting) the ones before it."""
        waited = [(source, j - self.k) for source, j in self.needs(self.k) if source.policy is not Policy.HELD]
        if not waited:
            return
        upper = min(min(source.newest - offset for source, offset in waited), self.limit - 1)
        candidate = self.k + (upper - self.k) // self.stride * self.stride
        while candidate > self.k and not self.complete(candidate):
            candidate -= self.stride
        if candidate <= self.k:
            return
        self.skipped += (candidate - self.k) // self.stride
        for source, j in self.needs(candidate):
            if source.policy is not Policy.HELD:
                source.discard_before(j)
        self.k = candidate

    # ------------------------------------------------------------------ serving

    def due_s(self, k: int) -> float:
        """Paced: the wall time the samples of step k are due (the wall clock starts when step 0's inputs are in)."""
        return self.flight_start_s + k * self.dt

    def _get_under_way(self) -> None:
        """The flight is under way: from now on the step timeout applies, counted from here."""
        self.under_way = True
        self.last_progress = self.clock()

    def check_timeout(self) -> None:
        """RuntimeError naming what the node waits for if no step was done for the step timeout.

        Until the flight is under way (the sim ran its first step: a follower received an input stamped after
        t_0) the start-up timeout applies instead: every node may still be loading its compiled kernels, and
        a follower that ran every step the samples of t_0 allow (the estimator's steps up to the next IMU
        sample) waits on the sim's first step, which waits on every other node's first command.
        """
        timeout = self.step_timeout_s if self.under_way else max(self.step_timeout_s, self.startup_timeout_s)
        if self.clock() - self.last_progress > timeout:
            raise RuntimeError(f"{self.name}: timeout after {timeout:g} s at t = {self.k * self.dt:.3f} s waiting "
                               f"for {self.waiting_for()}")

    def serve(self, wire: Wire) -> None:
        """Match the subscribers, then run the flight's steps until :meth:`finished` (see the module docstring)."""
        wire.wait_for_subscribers()
        self.start()
        if self.paced:
            self._serve_paced(wire)
            return
        while not self.finished():
            wire.spin(0.05)
            self.advance_if_requested()  # real time: a backlog the callbacks took without advancing
            self.check_timeout()

    def _serve_paced(self, wire: Wire) -> None:
        while not self.finished() and not self.complete(self.k, strict=True):  # the first step waits, as in lockstep
            if not wire.poll():
                self.sleep(self.poll_s)
            wire.spin(0.0)
            self.check_timeout()
        self.flight_start_s = self.clock()  # the wall clock starts: step k runs once t_{k+1} is due
        while not self.finished():
            due = self.due_s(self.k + 1)
            while (wait := due - self.clock()) > 0.0:
                wire.poll()  # an arrival is timed within one poll period
                self.sleep(min(wait, self.poll_s))
            wire.poll()
            if (self.k + 1) % FLUSH_STEPS == 0:
                wire.spin(0.0)
            self._run(self.k, self.k)

    def linger(self, wire: Wire, until: Callable[[], bool], timeout_s: float) -> None:
        """After the last step: keep taking inputs until ``until()`` or for at most ``timeout_s``."""
        deadline = self.clock() + timeout_s
        while not until() and self.clock() < deadline:
            if self.paced:
                if not wire.poll():
                    self.sleep(self.poll_s)
            else:
                wire.spin(0.005)
