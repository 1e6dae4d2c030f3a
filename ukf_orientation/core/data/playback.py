"""How a replay is paced: the decisions of the ``player`` node that need no ROS.

* :class:`ScheduleCursor`: the position in a replay schedule (:class:`.replay.Replay`'s
  ``ns`` / ``kind``), and what to publish next: at speed 0 everything up to and including
  the next main-stream event (:meth:`~ScheduleCursor.next_turn`), paced every event whose
  stamp is due (:meth:`~ScheduleCursor.due`);
* :func:`due_ns`: the recording stamp that is due ``elapsed`` seconds (steady clock) after
  the start at replay speed ``speed``;
* :func:`ack_window`: how many messages a publisher may send before it waits for their
  acknowledgement (speed 0, across processes);
* :class:`FollowState`: following the consumers' output (the ``follow_topic``): how far
  the replay runs ahead of it, when it stalled, when it has caught up at the end;
* :class:`FrameWindow`: following the camera's consumer (``follow_camera_topic``, the
  stitcher's ``camera/orientation``): how many frames sent it has not reached yet, so
  that a rate-0 replay waits for it as for the filter.

Stamps are integer nanoseconds; times of the steady clock are float seconds passed in by
the caller (nothing here reads a clock).
"""
from __future__ import annotations

from collections import deque
from typing import Sequence

from ..timestamps import NS_PER_S
from .replay import IMU

__all__ = ["ScheduleCursor", "due_ns", "ack_window", "FollowState", "FrameWindow",
           "ACK_WINDOW", "FOLLOW_STALL"]

#: speed 0: most messages a publisher sends before it waits for their acknowledgement
ACK_WINDOW = 5000
#: follow_topic: seconds (steady) without progress after which it is no longer followed
FOLLOW_STALL = 5.0


def due_ns(start_ns: int, elapsed: float, speed: float) -> float:
    """The recording stamp (ns) due ``elapsed`` wall seconds after a start at ``start_ns``
    replayed at ``speed`` (1.0 real time)."""
    return start_ns + elapsed * speed * NS_PER_S


def ack_window(depth: int, keep_all: bool) -> int:
    """Messages a publisher may have unacknowledged: at most half its KEEP_LAST history
    (so that it never overwrites a message not yet delivered), at most
    :data:`ACK_WINDOW`; KEEP_ALL (or no depth): :data:`ACK_WINDOW`."""
    if keep_all or depth <= 0:
        return ACK_WINDOW
    return max(1, min(ACK_WINDOW, depth // 2))


class ScheduleCursor:
    """Where a replay of the schedule ``ns`` / ``kind`` (one entry per event, sorted by
    stamp) stands. ``position``: the next event to publish; the ranges returned are
    ``range(position, j)``, and the cursor moves past them."""

    def __init__(self, ns: Sequence[int], kind: Sequence[int], main_kind: int = IMU):
        self.ns = ns
        self.kind = kind
        self.main_kind = main_kind
        self.position = 0

    @property
    def total(self) -> int:
        return len(self.ns)

    @property
    def at_end(self) -> bool:
        return self.position >= self.total

    @property
    def first_ns(self) -> int:
        return self.ns[0]

    def rewind(self) -> None:
        """Back to the first event (a loop)."""
        self.position = 0

    def next_turn(self) -> range:
        """Speed 0: the events up to and including the next main-stream one (the rest of
        the schedule when none is left)."""
        i = j = self.position
        kind, total, main = self.kind, self.total, self.main_kind
        while j < total and kind[j] != main:
            j += 1
        j = min(j + 1, total)
        self.position = j
        return range(i, j)

    def turn_holds(self, kind: int) -> bool:
        """Whether the next :meth:`next_turn` (not taken) holds an event of ``kind``."""
        kinds, total, main = self.kind, self.total, self.main_kind
        for j in range(self.position, total):
            if kinds[j] == kind:
                return True
            if kinds[j] == main:
                return False
        return False

    def due(self, stamp_ns: float) -> range:
        """Paced: the events stamped at or before ``stamp_ns`` not published yet."""
        i = j = self.position
        ns, total = self.ns, self.total
        while j < total and ns[j] <= stamp_ns:
            j += 1
        self.position = j
        return range(i, j)


class FollowState:
    """The consumers' output as the replay follows it (``follow_topic``).

    ``start_ns``: the first stamp replayed (the lead is counted from it until something
    is heard); :meth:`sent` records the stamp of each main-stream message published,
    :meth:`heard` the newest stamp taken from the consumers' output at steady time
    ``now``. ``off``: given up (:meth:`stalled` said so once)."""

    def __init__(self, lead_ns: int, start_ns: int = 0, now: float = 0.0):
        self.lead_ns = int(lead_ns)
        self.start_ns = int(start_ns)
        self.sent_ns: int | None = None
        self.heard_ns: int | None = None
        self.heard_at = now
        self.off = False

    def sent(self, ns: int) -> None:
        self.sent_ns = ns

    def heard(self, ns: int, now: float) -> None:
        if ns != self.heard_ns:
            self.heard_at = now
        self.heard_ns = ns

    def lead(self) -> int:
        """Stamp time (ns) the replay runs ahead of what was heard (of the start when
        nothing was); only once something was sent."""
        return self.sent_ns - (self.start_ns if self.heard_ns is None else self.heard_ns)

    def ahead_by_more_than(self, lead_ns: int) -> bool:
        """Whether, by what was heard so far, the replay is more than ``lead_ns`` ahead
        (never before anything was sent, never once given up)."""
        return not self.off and self.sent_ns is not None and self.lead() > lead_ns

    def stalled(self, now: float, waiting: bool, stall: float = FOLLOW_STALL) -> bool:
        """While the replay waits for the consumers (``waiting``): no progress for
        ``stall`` seconds and not caught up."""
        return (waiting and not self.off and self.heard_ns != self.sent_ns
                and now - self.heard_at > stall)

    def caught_up(self) -> bool:
        """The output has reached the last main-stream message sent (or nothing was)."""
        if self.sent_ns is None:
            return True
        return self.heard_ns is not None and self.heard_ns >= self.sent_ns


class FrameWindow:
    """The camera's consumer as a rate-0 replay follows it (``follow_camera_topic``): the
    stitcher publishes one ``camera/orientation`` per frame it stitched, stamped with the
    frame's stamp, and a frame counts as reached once a stamp at or after its own is
    heard (frames the consumer skips or drops are passed by the next one it stitches).

    :meth:`sent` records each frame published, :meth:`heard` the newest stamp taken from
    the output (both at steady time ``now``); :meth:`ahead` is whether ``frames`` or more frames
    sent are not reached yet (the replay then waits before its next frame). Every frame
    waits for the estimate after its stamp, and the replay stops *before* a frame, after
    every IMU sample stamped before it: the frames let through can always be stitched.
    A stamp newer than every frame sent is not this pass's (a loop restarted the
    stamps) and is ignored. ``off``: given up (:meth:`stalled` said so once)."""

    def __init__(self, frames: int, now: float = 0.0):
        self.frames = max(1, int(frames))
        self._unheard: deque[int] = deque()
        self.sent_ns: int | None = None
        self.heard_ns: int | None = None
        self.heard_at = now
        self.off = False

    @property
    def unheard(self) -> int:
        """Frames sent that the consumer's output has not reached yet."""
        return len(self._unheard)

    def sent(self, ns: int, now: float) -> None:
        if not self._unheard:
            self.heard_at = now     # a stall is counted from the first frame not reached
        self._unheard.append(int(ns))
        self.sent_ns = int(ns)

    def heard(self, ns: int, now: float) -> None:
        if self.sent_ns is None or ns > self.sent_ns:
            return                  # not a frame of this pass
        if ns != self.heard_ns:
            self.heard_at = now
        self.heard_ns = ns
        q = self._unheard
        while q and q[0] <= ns:
            q.popleft()

    def ahead(self, frames: int | None = None) -> bool:
        """At least ``frames`` (default: the window) frames sent not reached (never once
        given up)."""
        return not self.off and len(self._unheard) >= (self.frames if frames is None
                                                       else frames)

    def stalled(self, now: float, waiting: bool, stall: float = FOLLOW_STALL) -> bool:
        """While the replay waits for the consumer (``waiting``): frames not reached and
        no progress for ``stall`` seconds (since the last stamp heard, or the first
        frame not reached)."""
        return (waiting and not self.off and bool(self._unheard)
                and now - self.heard_at > stall)

    def caught_up(self) -> bool:
        """Every frame sent is reached (or none was sent)."""
        return not self._unheard

    def rewind(self, now: float) -> None:
        """A loop: the frames of the pass that ended are not waited for any more."""
        self._unheard.clear()
        self.sent_ns = self.heard_ns = None
        self.heard_at = now
