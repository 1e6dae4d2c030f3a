"""Magnetometer samples arriving on their own stream, fed to the filter in stamp order.

A node gets ``imu/mag`` and ``imu/data_raw`` on two topics, at two rates, in whatever
order the transport delivers them. :class:`MagStream` feeds each magnetometer sample to
:meth:`~.ukf.OrientationUKF.update_mag` right after the IMU sample whose stamp first
reaches it — the order :func:`~.ukf.estimate` uses offline (after IMU sample ``i`` every
magnetometer sample stamped in ``(ts[i-1], ts[i]]``) — whichever message arrived first:

* a sample stamped at or before the filter's last IMU stamp (it came late) is fed at
  once; the filter turns it into the body at its last IMU stamp with the last rate, or
  answers ``stale`` when it is more than ``mag_max_age`` old;
* a sample stamped after it (it came early) waits in a queue of at most
  :data:`QUEUE_LENGTH` samples until an IMU sample reaches its stamp
  (:meth:`MagStream.after_imu`); a full queue drops its oldest sample (counted);
* a sample stamped more than :data:`MAX_AHEAD` seconds after the filter's last IMU stamp
  (a magnetometer on another clock, a stamp 1000 s in the future) would wait for minutes,
  or for ever: it is dropped and counted as ``too_early`` (:attr:`MagStream.too_early`),
  on arrival, or for a sample that came before any IMU sample, at the first one.

Out-of-order (``rejected_stamp``), non-finite and too-old (``stale``) samples are counted
by the filter (``OrientationUKF.mag_counters``) and dropped; nothing raises. Stamps in
seconds, fields in tesla, body frame (REP 145).
"""
from __future__ import annotations

from collections import deque

from .ukf import MagStepResult, OrientationUKF

__all__ = ["MagStream", "QUEUE_LENGTH", "MAX_AHEAD"]

#: Most magnetometer samples held while waiting for the IMU (10 s at 100 Hz).
QUEUE_LENGTH = 1000
#: Farthest a magnetometer sample may be stamped after the filter's last IMU stamp to
#: wait for it, s (the queue's length in time at 100 Hz).
MAX_AHEAD = 10.0


class MagStream:
    """The queue between a magnetometer topic and the filter (see the module text).

    :attr:`dropped`: samples that left the queue unused (full queue, or :meth:`clear`
    after a reset of the filter); :attr:`too_early`: samples stamped more than
    ``max_ahead`` s after the filter's last IMU stamp, dropped."""

    def __init__(self, maxlen: int = QUEUE_LENGTH, max_ahead: float = MAX_AHEAD) -> None:
        self._queue: deque[tuple[float, tuple[float, float, float]]] = deque()
        self._maxlen = int(maxlen)
        self._max_ahead = float(max_ahead)
        self._unchecked = False          # samples queued before any IMU stamp
        self.dropped = 0
        self.too_early = 0

    def __len__(self) -> int:
        return len(self._queue)

    def offer(self, ukf: OrientationUKF, stamp: float,
              field: tuple[float, float, float]) -> MagStepResult | None:
        """One sample (``stamp`` s, ``field`` T): fed now (its result) when the filter's
        last IMU stamp has reached it, else queued (None)."""
        last = ukf.stamp
        if last is not None and not stamp > last:
            return ukf.update_mag(stamp, field)
        if last is not None and stamp - last > self._max_ahead:
            self.too_early += 1
            return None
        self._unchecked = self._unchecked or last is None
        if len(self._queue) >= self._maxlen:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append((stamp, field))
        return None

    def after_imu(self, ukf: OrientationUKF) -> list[MagStepResult]:
        """After an IMU step: feed every queued sample the filter's stamp has reached, in
        order; their results."""
        last = ukf.stamp
        out: list[MagStepResult] = []
        q = self._queue
        if self._unchecked and last is not None:
            self._unchecked = False
            keep = [s for s in q if not s[0] - last > self._max_ahead]
            self.too_early += len(q) - len(keep)
            q.clear()
            q.extend(keep)
        while q and last is not None and not q[0][0] > last:
            stamp, field = q.popleft()
            out.append(ukf.update_mag(stamp, field))
        return out

    def clear(self) -> None:
        """Forget the queued samples (the filter was reset: their stamps belong to the
        stream before it)."""
        self.dropped += len(self._queue)
        self._queue.clear()
        self._unchecked = False
