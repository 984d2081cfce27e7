"""Robot model: a URDF and an ordered joint list, wrapped around Pinocchio.

The model is not tied to one arm: any URDF whose listed joints are 1-DOF (revolute or
prismatic) works. Joints not listed are locked at zero, which is how the
OpenManipulator-X gripper fingers are dropped from the arm's dynamics.
"""

from __future__ import annotations

import os
import site
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ilc_ros.core.checks import FloatArray, as_vector
from ilc_ros.core.errors import IlcModelError

__all__ = ["RobotModel", "resolve_package_uri"]


def resolve_package_uri(uri: str, base_dir: Path | None = None) -> Path:
    """Turn ``package://pkg/rel``, an absolute path or a path relative to ``base_dir`` into a file.

    ``package://`` is looked up the way ament does (``<prefix>/share/<pkg>``) in
    ``AMENT_PREFIX_PATH`` and the running interpreter's prefix, and finally in this source
    tree, so an installed venv and a colcon workspace both resolve it without importing ROS.

    Raises
    ------
    IlcModelError
        If the file does not exist.
    """
    if uri.startswith("package://"):
        pkg, _, rel = uri[len("package://"):].partition("/")
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
        prefixes.append(sys.prefix)
        # cmeel wheels (example-robot-data, the example arms' URDFs) install a prefix of
        # their own inside site-packages
        prefixes += [str(Path(p) / "cmeel.prefix") for p in site.getsitepackages()]
        candidates = [Path(p) / "share" / pkg / rel for p in prefixes]
        # Source checkout: <repo>/ilc_ros/ilc_ros/core/model/robot.py -> <repo>/ilc_ros/<rel>
        candidates.append(Path(__file__).resolve().parents[2] / rel)
        for c in candidates:
            if c.is_file():
                return c
        if pkg == "example-robot-data":
            raise IlcModelError(f"cannot resolve {uri}: the example arms' URDFs come with "
                                "example-robot-data (pip install 'ilc_ros[arms]')")
        raise IlcModelError(f"cannot resolve {uri}: tried {[str(c) for c in candidates]}")
    path = Path(uri)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise IlcModelError(f"no such URDF file: {path}")
    return path


def _build_full_model(path: Path) -> pin.Model:
    """``pinocchio.buildModelFromUrdf`` with urdfdom's console output folded into the error.

    On a malformed file urdfdom prints its parse error straight to file descriptor 2
    (console_bridge), which would break the one-line error report of the runner. Its
    output is captured while parsing: on failure it becomes part of the (single-line)
    :class:`IlcModelError`; on success anything it printed (warnings) is passed on. If
    fd 2 cannot be redirected, the file is parsed without capturing.

    Raises
    ------
    IlcModelError
        If Pinocchio cannot build a model from the file.
    """
    error: Exception | None = None
    full: pin.Model | None = None
    captured = b""
    try:
        cap = tempfile.TemporaryFile()
    except OSError:
        cap = None
    saved = -1
    if cap is not None:
        try:
            if sys.stderr is not None:
                sys.stderr.flush()
            saved = os.dup(2)
            os.dup2(cap.fileno(), 2)
        except (OSError, ValueError):  # no usable fd 2: parse without capturing
            if saved >= 0:
                os.close(saved)
            saved = -1
    try:
        full = pin.buildModelFromUrdf(str(path))
    except Exception as exc:  # Pinocchio raises bare ValueError/RuntimeError
        error = exc
    finally:
        if saved >= 0:
            os.dup2(saved, 2)
            os.close(saved)
        if cap is not None:
            if saved >= 0:
                cap.seek(0)
                captured = cap.read()
            cap.close()
    if error is not None or full is None:
        detail = " ".join(str(error).split())
        text = " ".join(captured.decode(errors="replace").split())
        if text:
            detail = f"{detail} (urdfdom: {text})"
        raise IlcModelError(f"cannot parse URDF {path}: {detail}") from error
    if captured:
        os.write(2, captured)
    return full


class RobotModel:
    """Rigid-body model of the arm's listed joints, in the caller's joint order.

    Parameters
    ----------
    model : pinocchio.Model
        Reduced model holding exactly the listed joints.
    joints : sequence of str
        Joint names in the order every array of this class uses.

    Notes
    -----
    All vectors are ``(n,)`` arrays in ``joints`` order: positions [rad or m], velocities
    [rad/s], accelerations [rad/s²], efforts [N·m or N].
    """

    def __init__(self, model: pin.Model, joints: Sequence[str]) -> None:
        self.model = model
        self.data = model.createData()
        self.joints: tuple[str, ...] = tuple(joints)
        self.n = len(self.joints)
        idx = []
        for name in self.joints:
            jid = model.getJointId(name)
            idx.append(model.joints[jid].idx_q)
        self._idx = np.asarray(idx, dtype=np.intp)
        # Identity order is the common case: skip the gather/scatter on the hot path.
        self._identity = bool(np.array_equal(self._idx, np.arange(self.n)))
        self.lower: FloatArray = self._from_pin(np.asarray(model.lowerPositionLimit, float))
        self.upper: FloatArray = self._from_pin(np.asarray(model.upperPositionLimit, float))
        self.velocity_limit: FloatArray = self._from_pin(np.asarray(model.velocityLimit, float))

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        joints: Sequence[str],
        gravity: Sequence[float] | FloatArray = (0.0, 0.0, -9.81),
    ) -> RobotModel:
        """Load ``path`` and keep only ``joints`` (others locked at zero).

        Parameters
        ----------
        path : str or Path
            URDF file.
        joints : sequence of str
            Ordered names of the controlled 1-DOF joints.
        gravity : (3,) sequence [m/s²]
            Gravity in the world frame.

        Raises
        ------
        IlcModelError
            If the file cannot be parsed, a joint is missing, repeated or not 1-DOF.
        """
        path = Path(path)
        if not path.is_file():
            raise IlcModelError(f"no such URDF file: {path}")
        full = _build_full_model(path)
        if len(set(joints)) != len(joints) or not joints:
            raise IlcModelError(f"joint list must be non-empty and unique, got {list(joints)}")
        names = list(full.names)
        for name in joints:
            if name not in names:
                raise IlcModelError(f"joint {name!r} not in {path.name}; it has {names[1:]}",
                                    about_joints=True)
            j = full.joints[full.getJointId(name)]
            if j.nq != 1 or j.nv != 1:
                raise IlcModelError(f"joint {name!r} is not 1-DOF (nq={j.nq}, nv={j.nv})",
                                    about_joints=True)
        lock = [full.getJointId(nm) for nm in names[1:] if nm not in joints]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        model.gravity.linear = np.asarray(gravity, dtype=float)
        return cls(model, joints)

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> RobotModel:
        """Copy with every body's mass and rotational inertia (about its COM) scaled.

        The centres of mass stay where they are. Used to build a plant that differs
        from the nominal model the inverse dynamics uses.
        """
        model = self.model.copy()
        for i in range(1, model.njoints):
            inertia = model.inertias[i]
            model.inertias[i] = pin.Inertia(
                inertia.mass * mass_scale, inertia.lever.copy(), inertia.inertia * inertia_scale
            )
        return RobotModel(model, self.joints)

    def with_payload(
        self, mass: float, frame: str, com: Sequence[float] | FloatArray = (0.0, 0.0, 0.0)
    ) -> RobotModel:
        """Copy with a point mass ``mass`` [kg] rigidly attached at ``com`` [m] in ``frame``.

        Raises
        ------
        IlcModelError
            If ``frame`` is unknown.
        """
        if mass == 0.0:
            return self
        model = self.model.copy()
        if not model.existFrame(frame):
            raise IlcModelError(f"payload frame {frame!r} not in the model")
        fr = model.frames[model.getFrameId(frame)]
        placement = fr.placement * pin.SE3(np.eye(3), np.asarray(com, dtype=float))
        point = pin.Inertia(mass, np.zeros(3), np.zeros((3, 3)))
        model.inertias[fr.parentJoint] += placement.act(point)
        return RobotModel(model, self.joints)

    # -- ordering helpers -----------------------------------------------------------------
    def _to_pin(self, x: FloatArray) -> FloatArray:
        if self._identity:
            return x
        y = np.empty(self.n)
        y[self._idx] = x
        return y

    def _from_pin(self, y: FloatArray) -> FloatArray:
        if self._identity:
            return np.array(y, dtype=float)
        out: FloatArray = np.asarray(y, dtype=float)[self._idx]
        return out

    # -- dynamics -------------------------------------------------------------------------
    def rnea(self, q: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
        """Inverse dynamics ``tau = M(q) a + C(q, v) v + g(q)``.

        Parameters
        ----------
        q, v, a : (n,) ndarray [rad, rad/s, rad/s²]

        Returns
        -------
        tau : (n,) ndarray [N·m]
        """
        q = as_vector(q, self.n, "q")
        v = as_vector(v, self.n, "v")
        a = as_vector(a, self.n, "a")
        tau = pin.rnea(self.model, self.data, self._to_pin(q), self._to_pin(v), self._to_pin(a))
        return self._from_pin(tau)

    def aba(self, q: FloatArray, v: FloatArray, tau: FloatArray) -> FloatArray:
        """Forward dynamics: joint accelerations (n,) [rad/s²] for efforts ``tau`` [N·m]."""
        q = as_vector(q, self.n, "q")
        v = as_vector(v, self.n, "v")
        tau = as_vector(tau, self.n, "tau")
        ddq = pin.aba(self.model, self.data, self._to_pin(q), self._to_pin(v), self._to_pin(tau))
        return self._from_pin(ddq)

    def gravity(self, q: FloatArray) -> FloatArray:
        """Gravity torque g(q), (n,) [N·m]."""
        q = as_vector(q, self.n, "q")
        g = pin.computeGeneralizedGravity(self.model, self.data, self._to_pin(q))
        return self._from_pin(g)

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Joint-space inertia M(q), (n, n) [kg·m²], symmetric."""
        q = as_vector(q, self.n, "q")
        m = pin.crba(self.model, self.data, self._to_pin(q))
        m = np.triu(m) + np.triu(m, 1).T
        if self._identity:
            return np.array(m)
        return np.asarray(m[np.ix_(self._idx, self._idx)])

    def total_mass(self) -> float:
        """Mass of every body moved by the listed joints [kg]."""
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))
