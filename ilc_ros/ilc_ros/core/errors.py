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
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_CONFIG",
    "EXIT_INTERRUPTED",
    "exit_code",
    "error_line",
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


#: The exit codes of every command (``ilc_run_experiment``, ``ilc_sweep``,
#: ``ilc_identify``, ``ilc_report``, ``view_run``): the one mapping they share.
EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_INTERRUPTED = 0, 1, 2, 130


def exit_code(exc: BaseException) -> int:
    """The exit code a command ends with on ``exc``: 2 for bad input (a configuration
    error), 130 for Ctrl-C, 1 for any other failure."""
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    return EXIT_CONFIG if isinstance(exc, IlcConfigError) else EXIT_FAILED


def error_line(exc: BaseException) -> str:
    """``exc`` as the one line a command prints on stderr before it exits."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    return f"{'config error' if isinstance(exc, IlcConfigError) else 'error'}: {exc}"
