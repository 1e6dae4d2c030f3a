"""The camera frames of a ``run``: the frames the player published against the frames the
stitcher stitched, and what became of the others (no ROS).

Every frame published must be stitched, unless the stitcher skipped it on purpose
(``every_nth_frame``); any other is *lost*: too old for the estimates it still had, dropped
from a full queue, unreadable, still waiting at the end, or never received at all (lost on
the way, or still queued when the stitcher stopped). ``run`` fails naming how many unless
``--allow-frame-loss``.
"""
from __future__ import annotations

import ast
import re

__all__ = ["FrameAccount", "published_frames", "stitcher_counters"]

#: The player's summary line (PlayerNode.summary): the camera frames it published.
_PUBLISHED = re.compile(r"player summary: .*?\bcamera/image_raw (\d+)")
#: The stitcher's summary line (StitcherNode.summary).
_STITCHED = re.compile(r"stitched (\d+) of (\d+) frames")
_NOT_STITCHED = re.compile(r"not stitched: (\{[^}]*\})")

#: Counters of frames that did not make it, and how the account names them.
LOSSES = {
    "frames_too_old": "too old for the buffered estimates",
    "frames_overflow": "dropped from a full queue (max_pending)",
    "frames_lost": "sent but never received (sequence gaps)",
    "frames_pending_at_exit": "still waiting for their estimate at the end",
    "frames_bad_size": "of the wrong size",
    "frames_bad_message": "unreadable",
}


def published_frames(text: str | None) -> int | None:
    """The camera frames in the player's summary line (None: no such line)."""
    m = _PUBLISHED.search(text or "")
    return int(m.group(1)) if m else None


def stitcher_counters(text: str | None) -> dict | None:
    """The counters in the stitcher's summary line (``stitched X of Y frames ...; not
    stitched: {...}``): ``frames_stitched``, ``frames_received`` and the ones not stitched
    (None: no such line)."""
    m = _STITCHED.search(text or "")
    if m is None:
        return None
    counters = {"frames_stitched": int(m.group(1)), "frames_received": int(m.group(2))}
    rest = _NOT_STITCHED.search(text)
    if rest is not None:
        try:
            counters.update({str(k): int(v) for k, v in
                             ast.literal_eval(rest.group(1)).items()})
        except (ValueError, SyntaxError, AttributeError, TypeError):
            pass
    return counters


class FrameAccount:
    """``published`` frames (the player's count) against the stitcher's ``counters``
    (:attr:`~ukf_orientation.nodes.stitcher_node.StitcherNode.counters` or
    :func:`stitcher_counters`)."""

    def __init__(self, published: int, counters: dict) -> None:
        self.published = int(published)
        self.stitched = int(counters.get("frames_stitched", 0))
        self.skipped = int(counters.get("frames_skipped", 0))
        self.received = int(counters.get("frames_received", 0))
        self.kinds = {name: int(counters.get(key, 0)) for key, name in LOSSES.items()
                      if counters.get(key, 0)}
        # sent, and neither received nor counted as lost on the way (still queued when
        # the stitcher stopped, or lost without a trace)
        never = (self.published - self.received - int(counters.get("frames_lost", 0)))
        if never > 0:
            self.kinds["never received by the stitcher"] = never

    @property
    def lost(self) -> int:
        """Frames published that were neither stitched nor skipped on purpose."""
        return max(0, self.published - self.stitched - self.skipped)

    def line(self) -> str:
        """``frames: P published, S stitched[, K skipped (every_nth_frame)], L lost``."""
        skipped = (f", {self.skipped} skipped (every_nth_frame)" if self.skipped else "")
        return (f"frames: {self.published} published, {self.stitched} stitched{skipped}, "
                f"{self.lost} lost")

    def loss(self) -> str:
        """The loss in one sentence (what became of the frames lost)."""
        how = ", ".join(f"{n} {name}" for name, n in self.kinds.items())
        return (f"lost {self.lost} of the {self.published} camera frames the player "
                f"published" + (f" ({how})" if how else "")
                + f"; the panorama has the {self.stitched} stitched")
