"""ROS 2 message type names (``pkg/msg/Name``) → the installed Python message classes, as
the ``player`` (a bag's topics) and the ``recorder`` (the types it records) need them."""
from __future__ import annotations

import importlib

from ..core.errors import UkfOrientationError

__all__ = ["MessageTypeError", "message_class"]


class MessageTypeError(UkfOrientationError):
    """A type name that is no message type, or one not installed here."""


def message_class(msgtype: str):
    """The installed Python class of a ROS 2 type name (``pkg/msg/Name``, or
    ``pkg/Name``); :class:`MessageTypeError` with one line otherwise."""
    parts = str(msgtype).split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(p.isidentifier() for p in parts):
        raise MessageTypeError(f"not a ROS 2 message type name: {msgtype!r}")
    try:
        cls = getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        raise MessageTypeError(f"message type {msgtype} is not installed here (cannot import "
                               f"{parts[0]}.{parts[1]}.{parts[2]})") from None
    return cls
