"""The machine fingerprint under which the golden runs of ``tests/deep/data`` were made."""

from __future__ import annotations

from kspin.deep.system import fingerprint

__all__ = ["fingerprint"]
