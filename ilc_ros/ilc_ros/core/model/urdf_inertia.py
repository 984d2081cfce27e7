"""The links behind each moving body of a URDF, and identified inertias written back.

Pinocchio's body of a joint is the joint's child link plus every link fixed to it, or
attached through a joint that is not controlled (locked at zero, as the gripper fingers
are). :func:`body_parts` walks the URDF to list them with their placement in the joint's
frame (a child link's frame is its joint's frame), so that an identified scale of a body
(:mod:`ilc_ros.core.model.identify`) can be written back link by link (:func:`write_urdf`), each
link staying physical.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ilc_ros.core.checks import FloatArray
from ilc_ros.core.errors import IlcModelError

__all__ = ["BodyParts", "body_parts", "link_inertia", "split_inertia", "write_urdf"]


@dataclass(frozen=True)
class BodyParts:
    """One moving body's links, in its joint's frame.

    Attributes
    ----------
    joint : str
    links : tuple of str
    placements : tuple of pinocchio.SE3
        Each link's frame in the joint's frame.
    point, rotational : (10,) ndarray [kg, kg·m, kg·m²]
        Dynamic parameters (Pinocchio's order) of the links' point masses at their centres
        of mass, and of their rotational inertias about those centres, summed in the
        joint's frame: ``point + rotational`` is the body.
    """

    joint: str
    links: tuple[str, ...]
    placements: tuple[pin.SE3, ...]
    point: FloatArray
    rotational: FloatArray


def _floats(text: str | None, n: int, what: str) -> FloatArray:
    vals = np.array([float(x) for x in (text or " ".join(["0"] * n)).split()])
    if vals.shape != (n,):
        raise IlcModelError(f"{what}: expected {n} numbers, got {text!r}")
    return vals


def _origin(el: ET.Element | None) -> pin.SE3:
    origin = None if el is None else el.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, "origin xyz")
    rpy = _floats(None if origin is None else origin.get("rpy"), 3, "origin rpy")
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _links(root: ET.Element) -> dict[str, ET.Element]:
    return {str(link.get("name")): link for link in root.iter("link")}


def link_inertia(link: ET.Element) -> pin.Inertia:
    """The ``<inertial>`` of ``link`` as a Pinocchio inertia in the link's frame."""
    inertial = link.find("inertial")
    if inertial is None:
        return pin.Inertia.Zero()
    mass_el = inertial.find("mass")
    mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
    i_el = inertial.find("inertia")
    def g(k: str) -> float:
        return float(i_el.get(k, "0")) if i_el is not None else 0.0

    tensor = np.array([[g("ixx"), g("ixy"), g("ixz")], [g("ixy"), g("iyy"), g("iyz")],
                       [g("ixz"), g("iyz"), g("izz")]])
    return _origin(inertial).act(pin.Inertia(mass, np.zeros(3), tensor))


def split_inertia(inertia: pin.Inertia) -> tuple[FloatArray, FloatArray]:
    """Dynamic parameters (10,) of the point mass at the centre of mass, and of the rest."""
    point = pin.Inertia(inertia.mass, inertia.lever, np.zeros((3, 3))).toDynamicParameters()
    return point, inertia.toDynamicParameters() - point


def body_parts(source: Path, joints: Sequence[str]) -> list[BodyParts]:
    """Per controlled joint, the links that move with it (see the module docstring).

    Raises
    ------
    IlcModelError
        If the file cannot be parsed or a joint or link is missing.
    """
    try:
        root = ET.parse(source).getroot()
    except (ET.ParseError, OSError) as exc:
        raise IlcModelError(f"cannot read URDF {source}: {exc}") from exc
    links = _links(root)
    children: dict[str, list[ET.Element]] = {}
    by_name: dict[str, ET.Element] = {}
    for j in root.iter("joint"):
        by_name[str(j.get("name"))] = j
        parent = j.find("parent")
        children.setdefault(str(None if parent is None else parent.get("link")), []).append(j)
    parts = []
    for name in joints:
        if name not in by_name:
            raise IlcModelError(f"joint {name!r} not in {source}")
        child = by_name[name].find("child")
        first = str(None if child is None else child.get("link"))
        stack, found = [(first, pin.SE3.Identity())], []
        while stack:
            link, placement = stack.pop()
            if link not in links:
                raise IlcModelError(f"link {link!r} not in {source}")
            found.append((link, placement))
            for j in children.get(link, []):
                if j.get("name") in joints:
                    continue  # the next body
                c = j.find("child")
                stack.append((str(None if c is None else c.get("link")),
                              placement * _origin(j)))
        point, rot = np.zeros(10), np.zeros(10)
        for link, placement in found:
            p, r = split_inertia(placement.act(link_inertia(links[link])))
            point, rot = point + p, rot + r
        parts.append(BodyParts(name, tuple(k for k, _ in found),
                               tuple(p for _, p in found), point, rot))
    return parts


def _set_inertial(link: ET.Element, inertia: pin.Inertia) -> None:
    for old in link.findall("inertial"):
        link.remove(old)
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=" ".join(repr(float(x)) for x in inertia.lever),
                  rpy="0 0 0")
    ET.SubElement(el, "mass", value=repr(float(inertia.mass)))
    t = inertia.inertia
    ET.SubElement(el, "inertia", ixx=repr(float(t[0, 0])), ixy=repr(float(t[0, 1])),
                  ixz=repr(float(t[0, 2])), iyy=repr(float(t[1, 1])),
                  iyz=repr(float(t[1, 2])), izz=repr(float(t[2, 2])))


def write_urdf(source: Path, destination: Path, parts: Sequence[BodyParts],
               mass_scale: FloatArray, inertia_scale: FloatArray, payload: float = 0.0,
               payload_link: str | None = None) -> None:
    """Copy ``source`` to ``destination`` with every moving link's inertial scaled.

    Parameters
    ----------
    source, destination : Path
        URDF files.
    parts : sequence of BodyParts
        From :func:`body_parts` of ``source``.
    mass_scale, inertia_scale : (nb,) ndarray
        Per body, the factor on each of its links' mass (at an unchanged centre of mass)
        and on its rotational inertia.
    payload : float [kg]
        A point mass added at the origin of ``payload_link``.

    Raises
    ------
    IlcModelError
        If a link is missing.
    """
    tree = ET.parse(source, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    root = tree.getroot()
    links = _links(root)
    for b, body in enumerate(parts):
        for name in body.links:
            inertia = link_inertia(links[name])
            if inertia.mass > 0:
                p, r = split_inertia(inertia)
                _set_inertial(links[name], pin.Inertia.FromDynamicParameters(
                    mass_scale[b] * p + inertia_scale[b] * r))
    if payload > 0:
        if payload_link not in links:
            raise IlcModelError(f"payload link {payload_link!r} not in {source}")
        inertia = link_inertia(links[str(payload_link)]) + \
            pin.Inertia(payload, np.zeros(3), np.zeros((3, 3)))
        _set_inertial(links[str(payload_link)], inertia)
    ET.indent(tree)
    destination.parent.mkdir(parents=True, exist_ok=True)
    tree.write(destination, encoding="unicode", xml_declaration=True)
