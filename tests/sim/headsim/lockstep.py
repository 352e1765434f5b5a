"""Lockstep: simulated time advances only when every loop of the graph has answered (README, "Lockstep").

Each node started with ``-p lockstep:=true`` acknowledges on ``/lockstep/ack`` (head_msgs/LockstepAck):
- a periodic loop (a node's Rate), after each tick: it has done its work for every time before ``next_wake``;
- an event loop (one that answers each sample of a topic), after each answer: ``done_at`` is the answered
  sample's stamp (or ``answered_tick`` its counter, for LowState, which has no stamp), ``trigger_topic`` the topic.

Each step has three phases: the simulator publishes what it measured at ``now`` and waits for the event loops that
answer it, then publishes ``/clock`` = ``now`` and waits for the periodic loops, then waits for the event loops that
answer what those ticks sent (``joint_command``, ``point_tracker/query``, whose stamps the simulator reads); so a
periodic loop that ticks at ``now`` has the event loops' answers for ``now`` already (the tracker's track of the
image of ``now``), and a command of ``now`` is on the motors for the next step.
Before the simulator steps past sim time ``now`` it waits until no loop is *blocking*:
- a periodic loop blocks when ``next_wake + deadline_s <= now`` (it is due and has not reported the tick);
- an event loop blocks when the simulator published on its trigger topic at a stamp ``t`` it has not answered
  yet and ``t + deadline_s <= now``.
A loop that blocks longer than ``timeout_s`` of wall time is counted as a miss, reported and dropped (a dead
node must not freeze the world); its next acknowledgement registers it again.

This module is the bookkeeping only (no DDS), so its rules are tested on their own (tests/sim/tests/
test_lockstep.py); headsim.node feeds it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# Stamps are compared after a round trip through integer nanoseconds.
STAMP_EPS_S = 1e-6


# Samples numbered by (time, index among those sent at that time), g1_bridge's LowCmds in lockstep: one key per
# sample, ordered as sent. The index step is far above STAMP_EPS_S and far below a simulator step.
NUMBERED_INDEX_STEP_S = 1e-5
MAX_NUMBERED_INDEX = 99


def numbered_key(time_s: float, index: int) -> float:
    """The key of the ``index``-th sample sent at ``time_s``."""
    return time_s + min(index, MAX_NUMBERED_INDEX) * NUMBERED_INDEX_STEP_S


@dataclass
class Loop:
    name: str
    deadline_s: float = 0.0
    trigger_topic: str = ""  # event loops only
    next_wake_s: float = 0.0  # periodic loops
    answered_key: float = -math.inf  # event loops: newest sample answered (its stamp, or its tick)
    acks: int = 0

    @property
    def node(self) -> str:
        """The node's name without namespace: "/ns/point_tracker:images" → "point_tracker"."""
        return self.name.split(":", 1)[0].rsplit("/", 1)[-1]


@dataclass
class Barrier:
    timeout_s: float = 5.0
    expected_nodes: tuple[str, ...] = ()
    loops: dict[str, Loop] = field(default_factory=dict)
    misses: dict[str, int] = field(default_factory=dict)
    # Per topic: (key, stamp) of the samples published and not yet answered by every event loop on it, in order;
    # the key names a sample (its stamp, or its counter on a topic without stamps such as LowState).
    published: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    bad_acks: int = 0

    def on_ack(self, name: str, done_at_s: float, next_wake_s: float, trigger_topic: str, deadline_s: float,
               answered_tick: int = 0) -> None:
        if not name or not all(math.isfinite(v) for v in (done_at_s, next_wake_s, deadline_s)) or deadline_s < 0:
            self.bad_acks += 1
            return
        loop = self.loops.get(name)
        if loop is None:
            loop = self.loops[name] = Loop(name=name)
        loop.deadline_s, loop.trigger_topic = deadline_s, trigger_topic.lstrip("/")
        loop.acks += 1
        if loop.trigger_topic:
            loop.answered_key = max(loop.answered_key, float(answered_tick) if answered_tick else done_at_s)
        else:
            loop.next_wake_s = next_wake_s

    def add_receive_loop(self, name: str, topic: str) -> None:
        """The simulator's own receive loop ``name`` of ``topic``: waited for from the start (it acknowledges
        itself, see headsim.node)."""
        self.loops[name] = Loop(name, trigger_topic=topic.lstrip("/"))

    def on_published(self, topic: str, stamp_s: float, tick: int = 0, key: float | None = None) -> None:
        """A sample stamped ``stamp_s`` was published on ``topic`` (``tick``: its counter, for a topic whose
        samples carry one instead of a stamp; ``key``: what names it where several share a stamp, see
        :func:`numbered_key`). Only topics that event loops answer are kept."""
        topic = topic.lstrip("/")
        if any(loop.trigger_topic == topic for loop in self.loops.values()):
            name = key if key is not None else float(tick) if tick else stamp_s
            self.published.setdefault(topic, []).append((name, stamp_s))

    def _pending(self, loop: Loop) -> list[float]:
        """Stamps of the samples of the loop's topic it has not answered yet."""
        return [t for key, t in self.published.get(loop.trigger_topic, ()) if key > loop.answered_key + STAMP_EPS_S]

    def blocking(self, now_s: float, kinds: tuple[str, ...] = ("event", "periodic")) -> list[str]:
        """The loops (of ``kinds``) the simulator must wait for before it steps past ``now_s``."""
        out = []
        for loop in self.loops.values():
            if ("event" if loop.trigger_topic else "periodic") not in kinds:
                continue
            if loop.trigger_topic:
                pending = self._pending(loop)
                if pending and pending[0] + loop.deadline_s <= now_s + STAMP_EPS_S:
                    out.append(loop.name)
            elif loop.next_wake_s + loop.deadline_s <= now_s + STAMP_EPS_S:
                out.append(loop.name)
        self._forget_answered()
        return out

    def _forget_answered(self) -> None:
        for topic, stamps in self.published.items():
            answering = [loop for loop in self.loops.values() if loop.trigger_topic == topic]
            oldest = min((loop.answered_key for loop in answering), default=math.inf)
            stamps[:] = [(key, t) for key, t in stamps if key > oldest + STAMP_EPS_S]

    def miss(self, names: list[str]) -> None:
        """``names`` did not answer within ``timeout_s``: count them and stop waiting for them."""
        for name in names:
            self.misses[name] = self.misses.get(name, 0) + 1
            self.loops.pop(name, None)

    def missing_nodes(self) -> list[str]:
        """Expected nodes none of whose loops has acknowledged yet (the start waits for them)."""
        seen = {loop.node for loop in self.loops.values()}
        return [n for n in self.expected_nodes if n not in seen]

    def summary(self) -> dict:
        return {"loops": sorted(self.loops), "misses": dict(self.misses), "bad_acks": self.bad_acks}
