"""``diagnostic_msgs`` from plain values (the level constants are the message's)."""
from __future__ import annotations

from typing import Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["diagnostic_status", "diagnostic_array"]

_LEVELS = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR,
           3: DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: int, message: str,
                      values: Mapping[str, str]) -> DiagnosticStatus:
    """One status: ``level`` 0 OK, 1 WARN, 2 ERROR, 3 STALE; ``values`` as key/value text."""
    return DiagnosticStatus(level=_LEVELS[int(level)], name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def diagnostic_array(stamp, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = stamp
    return msg
