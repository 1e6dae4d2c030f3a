"""Late measurements at their own stamps: the filter with a short history.

A registered camera frame reaches the filter after the IMU samples of its stamp (the
stitcher waits for the orientation after the frame, registers it in milliseconds, and
the transport adds more). :class:`DelayedFilter` keeps, for the last
``camera_max_delay`` seconds, every input it fed the filter (IMU and magnetometer
samples, in the order fed) with the filter's state after each. A camera rotation stamped
``t`` is applied to the state of the last input at or before ``t`` (the rotation carried
back to that input's stamp with its rate), and the inputs since are filtered again, so
the result is what the filter would have given had the frame come on time. The stream
stays causal: what was published is not revised; the filter's present moves.

* a rotation stamped after the newest IMU sample waits (at most :data:`QUEUE_LENGTH`)
  until an IMU sample reaches it;
* one stamped before the history (older than ``camera_max_delay``, or before the
  filter's last (re)start) is counted as ``too_old``, one more than :data:`MAX_AHEAD`
  after the newest IMU sample as ``too_early`` (another clock);
* the filter's counters are not counted again by the re-filtering.

Without camera rotations the filter's outputs are the bare :class:`~.ukf.OrientationUKF`'s,
bit for bit (the history only copies states). Stamps in seconds (the IMU's clock; a
camera's offset is ``camera_time_offset``).
"""
from __future__ import annotations

import bisect
import copy
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from . import reference as ref
from .camera import CameraFusion, CameraResult, _qexp, _qmul, _qnorm
from .ukf import MagStepResult, OrientationUKF, StepResult

__all__ = ["DelayedFilter", "QUEUE_LENGTH", "MAX_AHEAD"]

#: Most camera rotations held while waiting for the IMU to reach their stamps.
QUEUE_LENGTH = 100

#: Seconds a rotation may be stamped after the newest IMU sample and still wait for it;
#: beyond, it is dropped and counted (``too_early``): a camera on another clock.
MAX_AHEAD = 10.0

_IMU = 0
_MAG = 1
_STARTS = (StepResult.INITIALIZED, StepResult.RESET)


class DelayedFilter:
    """An :class:`~.ukf.OrientationUKF` (``.ukf``) with a history for late camera
    rotations (see the module text). Feed it as the filter: :meth:`update`,
    :meth:`update_mag`; and :meth:`add_rotation` for each registered frame."""

    def __init__(self, ukf: OrientationUKF) -> None:
        self.ukf = ukf
        self.fusion = CameraFusion(ukf.params)
        self._stamps: deque[float] = deque()
        self._events: deque[tuple] = deque()      # (kind, stamp, inputs, state)
        self._pending: list[tuple[float, NDArray, float]] = []
        #: inputs filtered again after a late rotation
        self.replayed = 0
        #: rotations applied at a stamp before the newest input's
        self.late = 0
        self._gyro_missing_at = -math.inf

    # ---- the filter's interface ---------------------------------------------------------
    @property
    def stamp(self) -> float | None:
        return self.ukf.stamp

    @property
    def counters(self) -> dict[str, int]:
        """Camera rotations by what was done with them (:class:`~.camera.CameraResult`)."""
        return self.fusion.counters

    def replace_filter(self, ukf: OrientationUKF) -> None:
        """Continue on ``ukf`` (the same state on another backend): the history stays."""
        self.ukf = ukf
        self.fusion.params = ukf.params

    def reset(self) -> None:
        """The filter's reset (``~/reset``): the history and the queue go, the panorama's
        frame stays (the panorama is the same), the next frame sets the heading."""
        self.ukf.reset()
        self._clear()
        self.fusion.filter_restarted()

    def update(self, stamp: float, accel, gyro, gyro_valid: bool = True,
               accel_valid: bool = True) -> StepResult:
        """:meth:`.ukf.OrientationUKF.update`, kept in the history; then the queued
        rotations it reached."""
        ukf = self.ukf
        if not gyro_valid:
            self._camera_rate(stamp)
        result = ukf.update(stamp, accel, gyro, gyro_valid, accel_valid)
        if result in _STARTS:
            self._clear()
            self.fusion.filter_restarted()
        if result is StepResult.REJECTED_DT or result is StepResult.REJECTED_NONFINITE:
            return result
        if not gyro_valid:
            self._gyro_missing_at = float(ukf.mem[ref.MEM_STAMP])
        self._record(_IMU, float(ukf.mem[ref.MEM_STAMP]),
                     (stamp, np.array(accel, float), np.array(gyro, float),
                      bool(gyro_valid), bool(accel_valid)))
        if self._pending:
            self._apply_pending()
        return result

    def update_mag(self, stamp: float, field) -> MagStepResult:
        """:meth:`.ukf.OrientationUKF.update_mag`, kept in the history."""
        result = self.ukf.update_mag(stamp, field)
        if self.ukf.initialized:
            self._record(_MAG, self._stamps[-1] if self._stamps else float(stamp),
                         (stamp, np.array(field, float)))
        return result

    # ---- the camera -----------------------------------------------------------------------
    def add_rotation(self, stamp: float, q_pb: NDArray,
                     variance: float = math.nan) -> CameraResult | None:
        """One registered frame: the body→panorama rotation ``q_pb`` (scalar first)
        stamped ``stamp`` (camera clock), ``variance`` the registration's own per axis
        (rad²; ``camera_noise²`` is the floor). Applied at its stamp (its result), or
        queued until the IMU reaches it (None)."""
        q_pb = np.asarray(q_pb, dtype=float)
        t = float(stamp) - self.ukf.params.camera_time_offset - self.fusion.time_offset
        if not (math.isfinite(t) and q_pb.shape == (4,) and np.isfinite(q_pb).all()
                and float(q_pb @ q_pb) > 0.0):
            return self.fusion.count(CameraResult.REJECTED_NONFINITE)
        last = self.ukf.stamp
        if last is not None and t - last > MAX_AHEAD:
            return self.fusion.count(CameraResult.TOO_EARLY)
        if last is None or t > last:
            if len(self._pending) >= QUEUE_LENGTH:
                self._pending.pop(0)
                self.fusion.count(CameraResult.DROPPED)
            bisect.insort(self._pending, (t, q_pb, variance), key=lambda e: e[0])
            return None
        return self._apply(t, q_pb, variance)

    def orientation_covariance(self) -> NDArray:
        """The published orientation covariance (rad², world axes): the filter's
        (:meth:`.ukf.OrientationUKF.orientation_covariance`) and, with the camera in the
        loop, what the panorama's frame adds
        (:meth:`~.camera.CameraFusion.published_covariance`)."""
        return self.ukf.orientation_covariance() + self.fusion.published_covariance()

    @property
    def pending(self) -> int:
        """Rotations waiting for the IMU to reach their stamps."""
        return len(self._pending)

    def _apply_pending(self) -> None:
        last = self.ukf.stamp
        while self._pending and last is not None and not self._pending[0][0] > last:
            t, q_pb, variance = self._pending.pop(0)
            self._apply(t, q_pb, variance)

    def _apply(self, t: float, q_pb: NDArray, variance: float) -> CameraResult:
        j = bisect.bisect_right(self._stamps, t) - 1
        if j < 0:
            return self.fusion.count(CameraResult.TOO_OLD)
        self.late += j < len(self._stamps) - 1
        ukf = self.ukf
        _, te, _, state = self._events[j]
        self._restore(state)
        accel = self._accel_before(j)
        # The rotation carried back to the input's stamp with the rate there (body side).
        w = ukf.mem[ref.MEM_RATE:ref.MEM_RATE + 3]
        q_at = _qmul(_qnorm(q_pb), _qexp(-w * (t - te)))
        result = self.fusion.fuse(t, ukf.q, ukf.x, ukf.P, ukf.mem, q_at, accel, variance,
                                  w.copy(), self._gyro_missing_at)
        if result is CameraResult.REJECTED or result is CameraResult.ANCHORED:
            self._restore(self._events[-1][3])
            return result
        self._events[j] = self._events[j][:3] + (self._snapshot(),)
        self._replay(j + 1)
        return result

    def _camera_rate(self, stamp: float) -> None:
        """A gyro sample is missing: the rate the filter carries over it (which would
        decay to 0 with ``missing_gyro_decay_time``) is the camera's, from the last two
        used frames (:meth:`~.camera.CameraFusion.rate_at`), when there is one. The
        attitude's random walk (``missing_gyro_noise``) is as without it."""
        ukf = self.ukf
        last = ukf.stamp
        if last is None:
            return
        dt = float(stamp) - last
        tau = ukf.params.missing_gyro_decay_time
        if not (0.0 < dt <= ukf.params.max_dt and dt < 50.0 * tau):
            return                          # (beyond 50 τ the carried rate is gone anyway)
        w = self.fusion.rate_at(float(stamp))
        if w is None:
            return
        # the filter decays the carried rate by exp(-dt/τ) before it uses it
        ukf.mem[ref.MEM_RATE:ref.MEM_RATE + 3] = w * math.exp(dt / tau)

    # ---- the history ----------------------------------------------------------------------
    def _snapshot(self) -> tuple:
        f = self.ukf
        return (f.q.copy(), f.x.copy(), f.P.copy(), f.mem.copy(), f.flags.copy(),
                f.magmem.copy())

    def _restore(self, state: tuple) -> None:
        f = self.ukf
        f.q[:], f.x[:], f.P[:], f.mem[:], f.flags[:], f.magmem[:] = state

    def _record(self, kind: int, t: float, inputs: tuple) -> None:
        self._stamps.append(t)
        self._events.append((kind, t, inputs, self._snapshot()))
        horizon = t - self.ukf.params.camera_max_delay
        while len(self._stamps) > 1 and self._stamps[0] < horizon:
            self._stamps.popleft()
            self._events.popleft()

    def _clear(self) -> None:
        self._stamps.clear()
        self._events.clear()
        for _ in self._pending:
            self.fusion.count(CameraResult.DROPPED)
        self._pending.clear()

    def _accel_before(self, j: int) -> NDArray | None:
        for k in range(j, -1, -1):
            kind, _, inputs, _ = self._events[k]
            if kind == _IMU:
                return inputs[1] if inputs[4] else None
        return None

    def _replay(self, start: int) -> None:
        """Filter the inputs from ``start`` on again from the restored state, their
        states renewed; the filter's counters as they were."""
        ukf = self.ukf
        counters = copy.copy(ukf.counters)
        mag_counters = dict(ukf.mag_counters)
        for k in range(start, len(self._events)):
            kind, t, inputs, _ = self._events[k]
            if kind == _IMU:
                stamp, a, g, gv, av = inputs
                if not gv:
                    self._camera_rate(stamp)
                ukf.update(stamp, a, g, gv, av)
            else:
                ukf.update_mag(inputs[0], inputs[1])
            self._events[k] = (kind, t, inputs, self._snapshot())
            self.replayed += 1
        ukf.counters = counters
        ukf.mag_counters = mag_counters
