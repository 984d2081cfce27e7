"""Pure numpy/Pinocchio core of ilc_ros: no rclpy import may appear under this package."""

from ilc_ros.core.errors import (
    IlcConfigError,
    IlcError,
    IlcModelError,
    IlcShapeError,
    IlcValueError,
)

__all__ = ["IlcConfigError", "IlcError", "IlcModelError", "IlcShapeError", "IlcValueError"]
