"""Pairing camera frames with orientation estimates by stamp, as frames and estimates
arrive (the stitcher node's policy, kept here so that it is tested without ROS).

A frame is paired with the orientation at its stamp, slerp-interpolated between the
neighbouring estimates (:class:`~ukf_orientation.core.panorama.projection.OrientationBuffer`).
A frame newer than the latest estimate *waits* until an estimate at or after its stamp
arrives, whatever the wall clock or the camera stream do meanwhile: at a replay rate of 0
across processes the frames run far ahead of a filter that is still working through its
queue, and a frame must not be given up because of that. The only bound is memory: at most
``max_pending`` frames wait; beyond that the oldest is dropped (``overflow``). A frame
older than the oldest buffered estimate can never be paired and is dropped (``too_old``).

Stamps are seconds (float) of the header stamps; ``q`` is body→world, scalar first
``(w, x, y, z)``.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .projection import LookupStatus, OrientationBuffer

__all__ = ["FramePairing", "Paired", "Dropped", "TOO_OLD", "OVERFLOW"]

#: Why a frame was dropped (:attr:`Dropped.reason`).
TOO_OLD, OVERFLOW = "too_old", "overflow"


@dataclass(frozen=True)
class Paired:
    """A frame and its orientation (``q`` body→world ``(w, x, y, z)``); ``tag``: what the
    caller gave with the frame (e.g. its header stamp)."""

    stamp: float
    frame: Any
    q: NDArray[np.float64]
    tag: Any = None


@dataclass(frozen=True)
class Dropped:
    """A frame given up: ``reason`` :data:`TOO_OLD` or :data:`OVERFLOW`."""

    stamp: float
    reason: str


class FramePairing:
    """Frames waiting for their orientation, resolved as estimates arrive (see the module
    docstring). :class:`~ukf_orientation.core.panorama.projection.ProjectionError` for a bad
    estimate (from the buffer); nothing else raises."""

    def __init__(self, capacity: int = 2000, max_pending: int = 30,
                 reset_jump: float = 1.0) -> None:
        self.orientations = OrientationBuffer(capacity, reset_jump)
        self.max_pending = int(max_pending)
        self._pending: deque[tuple[float, Any, Any]] = deque()

    @property
    def pending(self) -> int:
        """Frames waiting for an estimate at or after their stamp."""
        return len(self._pending)

    def clear_pending(self) -> int:
        """Forget the waiting frames (at shutdown); returns how many there were."""
        n = len(self._pending)
        self._pending.clear()
        return n

    def add_orientation(self, stamp: float, q: ArrayLike
                        ) -> tuple[bool, list[Paired], list[Dropped]]:
        """Store one estimate; returns ``(reset, paired, dropped)``: whether the buffer was
        reset by a jump back in time, and what became of the waiting frames."""
        reset = self.orientations.add(stamp, q)
        paired: list[Paired] = []
        dropped: list[Dropped] = []
        if self._pending:
            keep: deque = deque()
            for item in self._pending:
                status, qi = self.orientations.lookup(item[0])
                if status is LookupStatus.OK:
                    paired.append(Paired(item[0], item[1], qi, item[2]))
                elif status is LookupStatus.TOO_OLD:
                    dropped.append(Dropped(item[0], TOO_OLD))
                else:
                    keep.append(item)
            self._pending = keep
        return reset, paired, dropped

    def add_frame(self, stamp: float, frame: Any, tag: Any = None
                  ) -> tuple[Paired | None, list[Dropped]]:
        """One frame: ``(Paired, [])`` when its orientation is known, else ``(None,
        dropped)``: it waits (``dropped`` then holds the oldest waiting frames beyond
        ``max_pending``, if any) or it is itself :data:`TOO_OLD`."""
        t = float(stamp)
        status, q = self.orientations.lookup(t)
        if status is LookupStatus.OK:
            return Paired(t, frame, q, tag), []
        if status is LookupStatus.TOO_OLD:
            return None, [Dropped(t, TOO_OLD)]
        self._pending.append((t, frame, tag))
        return None, self.trim()

    def trim(self) -> list[Dropped]:
        """Drop the oldest waiting frames beyond ``max_pending`` (also after lowering it)."""
        dropped = []
        while len(self._pending) > self.max_pending:
            dropped.append(Dropped(self._pending.popleft()[0], OVERFLOW))
        return dropped
