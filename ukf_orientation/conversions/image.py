"""``sensor_msgs/Image`` ↔ numpy.

* In (:func:`image_to_rgb`): ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8`` and ``mono8`` (8 bits per
  channel, any row ``step`` ≥ ``width × channels`` — padded rows are fine). The result is
  always an ``(H, W, 3)`` uint8 **RGB** array (mono is replicated into three channels,
  alpha dropped). ``rgb8`` with no row padding is a zero-copy read-only view of the
  message's buffer; the other encodings are converted copies.
* Out (:func:`rgb_to_image`): ``(H, W, 3)`` uint8 → ``rgb8`` with ``step = 3 W``,
  ``is_bigendian = 0``, the stamp and frame id given.

Anything else raises :class:`ImageConversionError` with a one-line reason (unsupported
encoding, zero size, a ``step`` shorter than a row, too little data).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from sensor_msgs.msg import Image

from ..core.errors import UkfOrientationError

__all__ = ["ImageConversionError", "SUPPORTED_ENCODINGS", "image_to_rgb", "rgb_to_image"]

#: Encodings :func:`image_to_rgb` reads, with their channel counts.
SUPPORTED_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}


class ImageConversionError(UkfOrientationError):
    """A ``sensor_msgs/Image`` that cannot be read as (or made from) an 8-bit RGB image."""


def image_to_rgb(msg: Image) -> NDArray[np.uint8]:
    """``sensor_msgs/Image`` → ``(H, W, 3)`` uint8 RGB (see the module docstring)."""
    enc = str(msg.encoding).lower()
    ch = SUPPORTED_ENCODINGS.get(enc)
    if ch is None:
        raise ImageConversionError(
            f"unsupported image encoding {msg.encoding!r} (supported: "
            f"{', '.join(SUPPORTED_ENCODINGS)})")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ImageConversionError(f"image has zero size ({w}x{h})")
    row = w * ch
    if step < row:
        raise ImageConversionError(
            f"image step {step} is shorter than a row of {w} {enc} pixels ({row} bytes)")
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    need = step * (h - 1) + row
    if buf.size < need or buf.size > step * h:
        # Too long is as wrong as too short: the message's width, height, step or
        # encoding do not describe its data (e.g. 4-channel pixels labelled rgb8).
        raise ImageConversionError(
            f"image data has {buf.size} bytes; {w}x{h} {enc} with step {step} needs "
            f"{step * h}")
    if step == row:
        a = buf[: h * row].reshape(h, w, ch)
    else:
        a = np.lib.stride_tricks.as_strided(buf, shape=(h, w, ch), strides=(step, ch, 1))
    if enc == "rgb8":
        if step != row:
            a = a.copy()
        a.flags.writeable = False
        return a
    if enc == "mono8":
        return np.repeat(a, 3, axis=2)
    if enc == "rgba8":
        return np.ascontiguousarray(a[..., :3])
    return np.ascontiguousarray(a[..., 2::-1])  # bgr8 / bgra8: reverse the first three


def rgb_to_image(rgb: NDArray, stamp=None, frame_id: str = "", msg: Image | None = None) -> Image:
    """``(H, W, 3)`` uint8 RGB → ``sensor_msgs/Image`` ``rgb8`` (fills ``msg`` if given).

    ``stamp`` is a ``builtin_interfaces/Time`` (copied) or ``None`` (left as is)."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ImageConversionError(f"an rgb8 image needs shape (H, W, 3), got {a.shape}")
    if a.dtype != np.uint8:
        raise ImageConversionError(f"an rgb8 image needs uint8 values, got {a.dtype}")
    if msg is None:
        msg = Image()
    if stamp is not None:
        msg.header.stamp.sec = stamp.sec
        msg.header.stamp.nanosec = stamp.nanosec
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = "rgb8"
    msg.is_bigendian = 0
    msg.step = 3 * msg.width
    msg.data = np.ascontiguousarray(a).tobytes()
    return msg
