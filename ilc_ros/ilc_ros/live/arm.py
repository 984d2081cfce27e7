"""The arm for Foxglove's 3D panel: a URDF with visuals, and its link transforms.

The project's URDF carries dynamics only (no visuals, no meshes). The 3D panel draws a
URDF's visuals at the TF frames of its links, so :func:`display_urdf` adds simple
geometry (a cylinder from each link's frame to each child joint, a sphere at each joint)
and :class:`ArmKinematics` computes the parent -> child transform of every joint, as
robot_state_publisher would (fixed joints once, on ``/tf_static``; movable ones for
each sample, on ``/tf``). No ROS import: numpy and the standard library only.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilc_ros.core.errors import IlcConfigError

__all__ = ["Joint", "ArmKinematics", "display_urdf", "quat_from_rpy", "quat_mul"]

#: Radius of the drawn links [m] and of the joint spheres [m].
LINK_RADIUS = 0.012
JOINT_RADIUS = 0.018
Quat = tuple[float, float, float, float]


def quat_from_rpy(r: float, p: float, y: float) -> Quat:
    """Quaternion ``(x, y, z, w)`` of URDF's fixed-axis roll-pitch-yaw ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr, cp, sp = math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a * b`` of quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _vec(text: str | None, default: str) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in (text or default).split())
    return (x, y, z)


@dataclass(frozen=True)
class Joint:
    """One URDF joint: ``parent`` -> ``child`` link, its origin and (movable) axis."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]


def _joints(root: ET.Element) -> list[Joint]:
    out = []
    for j in root.iter("joint"):
        origin = j.find("origin")
        axis = j.find("axis")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise IlcConfigError("robot.urdf", j.get("name"), "joint without parent or child")
        out.append(Joint(str(j.get("name")), str(j.get("type")), str(parent.get("link")),
                         str(child.get("link")),
                         _vec(origin.get("xyz") if origin is not None else None, "0 0 0"),
                         _vec(origin.get("rpy") if origin is not None else None, "0 0 0"),
                         _vec(axis.get("xyz") if axis is not None else None, "1 0 0")))
    return out


class ArmKinematics:
    """Joint transforms of a URDF for the ``robot.joints`` it moves.

    Parameters
    ----------
    urdf : Path
        The robot's URDF.
    joints : list of str
        The configured joints, in the order of the positions passed to :meth:`moving`.
    """

    def __init__(self, urdf: Path, joints: list[str]) -> None:
        try:
            self.root = ET.parse(urdf).getroot()
        except (OSError, ET.ParseError) as exc:
            raise IlcConfigError("robot.urdf", str(urdf), f"cannot read it: {exc}") from exc
        self.joints = _joints(self.root)
        by_name = {j.name: j for j in self.joints}
        missing = [n for n in joints if n not in by_name]
        if missing:
            raise IlcConfigError("robot.joints", missing, f"not joints of {urdf}")
        self.movable = [by_name[n] for n in joints]
        self.fixed = [j for j in self.joints if j.kind == "fixed"]
        self._origin = [quat_from_rpy(*j.rpy) for j in self.movable]
        names = {j.child for j in self.joints}
        self.root_link = next((j.parent for j in self.joints if j.parent not in names), "world")

    def static(self) -> list[tuple[str, str, tuple[float, float, float], Quat]]:
        """``(parent, child, xyz [m], quat)`` of every fixed joint."""
        return [(j.parent, j.child, j.xyz, quat_from_rpy(*j.rpy)) for j in self.fixed]

    def moving(self, q: np.ndarray) -> list[tuple[str, str, tuple[float, float, float], Quat]]:
        """``(parent, child, xyz [m], quat)`` of every configured joint at ``q`` (n,) [rad]."""
        out = []
        for j, base, angle in zip(self.movable, self._origin, q, strict=True):
            ax = np.asarray(j.axis, dtype=float)
            ax = ax / (np.linalg.norm(ax) or 1.0)
            if j.kind == "prismatic":
                xyz = tuple(float(o + a * angle) for o, a in zip(j.xyz, ax, strict=True))
                out.append((j.parent, j.child, xyz, base))
                continue
            s, c = math.sin(float(angle) / 2), math.cos(float(angle) / 2)
            rot = (float(ax[0]) * s, float(ax[1]) * s, float(ax[2]) * s, c)
            out.append((j.parent, j.child, j.xyz, quat_mul(base, rot)))
        return out  # type: ignore[return-value]


def display_urdf(urdf: Path) -> str:
    """``urdf`` with simple visuals on every link, as XML text for ``/robot_description``.

    Links that already have visuals keep them; the others get a cylinder to each child
    joint's origin and a sphere at their own frame (a joint), so the arm's shape shows.
    """
    root = ET.parse(urdf).getroot()
    joints = _joints(root)
    ET.SubElement(ET.SubElement(root, "material", name="ilc_link"), "color",
                  rgba="0.85 0.45 0.1 1")
    ET.SubElement(ET.SubElement(root, "material", name="ilc_joint"), "color",
                  rgba="0.2 0.2 0.25 1")
    for link in root.iter("link"):
        if link.find("visual") is not None:
            continue
        name = link.get("name")
        if any(j.child == name for j in joints):
            _visual(link, "sphere", {"radius": f"{JOINT_RADIUS}"}, (0.0, 0.0, 0.0),
                    (0.0, 0.0, 0.0), "ilc_joint")
        for j in joints:
            length = math.dist(j.xyz, (0.0, 0.0, 0.0))
            if j.parent != name or length < 1e-6:
                continue
            x, y, z = j.xyz
            rpy = (0.0, math.atan2(math.hypot(x, y), z), math.atan2(y, x))
            _visual(link, "cylinder", {"radius": f"{LINK_RADIUS}", "length": f"{length:.6f}"},
                    (x / 2, y / 2, z / 2), rpy, "ilc_link")
    return ET.tostring(root, encoding="unicode")


def _visual(link: ET.Element, shape: str, attrs: dict[str, str],
            xyz: tuple[float, float, float], rpy: tuple[float, float, float],
            material: str) -> None:
    vis = ET.SubElement(link, "visual")
    ET.SubElement(vis, "origin", xyz=" ".join(f"{v:.6f}" for v in xyz),
                  rpy=" ".join(f"{v:.6f}" for v in rpy))
    ET.SubElement(ET.SubElement(vis, "geometry"), shape, attrs)
    ET.SubElement(vis, "material", name=material)
