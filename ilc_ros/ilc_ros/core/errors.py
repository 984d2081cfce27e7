"""Named errors raised at the core's boundary.

Every error the core raises on bad input is one of these, so callers (the offline
runner, the nodes) can catch them by kind and report them without a traceback.
"""

from __future__ import annotations

__all__ = [
    "IlcError",
    "IlcConfigError",
    "IlcShapeError",
    "IlcValueError",
    "IlcModelError",
    "IlcTimeoutError",
]


class IlcError(Exception):
    """Base class of every error raised by :mod:`ilc_ros.core`."""


class IlcConfigError(IlcError, ValueError):
    """A configuration key holds a bad value.

    Parameters
    ----------
    key : str
        Dotted path of the offending key, e.g. ``controller.kp``.
    value : object
        The value found there.
    reason : str
        What is wrong with it.
    """

    def __init__(self, key: str, value: object, reason: str) -> None:
        self.key = key
        self.value = value
        self.reason = reason
        super().__init__(f"{key}={value!r}: {reason}")


class IlcShapeError(IlcError, ValueError):
    """An array argument has the wrong shape."""


class IlcValueError(IlcError, ValueError):
    """An array argument holds non-finite or out-of-range values."""


class IlcModelError(IlcError, RuntimeError):
    """The robot description cannot be loaded or does not fit the joint list.

    Attributes
    ----------
    about_joints : bool
        True when the file is fine but the joint list does not fit it.
    """

    def __init__(self, message: str, about_joints: bool = False) -> None:
        super().__init__(message)
        self.about_joints = about_joints


class IlcTimeoutError(IlcError, TimeoutError):
    """An input the protocol waits for did not come in time (e.g. lockstep's command)."""
