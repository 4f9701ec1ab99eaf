"""The one format of kspin's validation errors, for kspin.exact and kspin.deep alike.

Bad input raises ``ValueError("<parameter>: got <value>, accepted: <range or description>")``
before any work: the parameter first, what was given, what would have been accepted.
"""

from __future__ import annotations

import numpy as np

_NO_VALUE = object()


def _shown(value: object) -> str:
    if isinstance(value, np.generic):  # np.float64(0.5) -> 0.5
        value = value.item()
    return repr(value)


def invalid(name: str, value: object = _NO_VALUE, accepted: str = "", *,
            got: str | None = None) -> ValueError:
    """The one validation message of kspin: ``"<name>: got <value>, accepted: <accepted>"``.

    ``value`` is shown with ``repr`` (a numpy scalar as the Python number); ``got`` replaces
    that where the value itself is not the point (``got="shape (3, 2)"``, ``got="non-finite
    entries"``). Returned, not raised: call sites read ``raise invalid(...)``.
    """
    assert accepted and (got is not None or value is not _NO_VALUE), "give accepted, value or got"
    if got is None:
        got = _shown(value)
    return ValueError(f"{name}: got {got}, accepted: {accepted}")
