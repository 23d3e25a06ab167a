"""The robot's frames for /tf and /tf_static: its URDF's tree, parent link → child link
(docs/model.md#frames-in-the-log).

Every URDF joint is a transform from its parent link to its child link, named as in the URDF.
A moving joint's transform is its placement × its motion, f_P⁻¹ · X_j · M_j(q_j) · f_C (f_P, f_C
the links in their joints' frames), on /tf at every sample; a fixed joint's, and a locked one's
(robot.locked_joints, held in the reduced model), is constant and goes once to /tf_static, with
``world`` → the root link (the base placement) and the contact frame C in its URDF frame (the
tool offset).
"""

from __future__ import annotations

import contextlib
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from typing import cast

import numpy as np
import pinocchio as pin

__all__ = ["FixedTransform", "FrameTree", "frame_tree", "urdf_joints"]

WORLD = "world"


@dataclass(frozen=True, slots=True)
class FixedTransform:
    """A constant transform: ``child`` in ``parent``, translation xyz [m], rotation xyzw."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class FrameTree:
    """The robot's transforms: the constant ones (/tf_static) and, in the order of q, the
    ``(child, parent)`` links of every moving joint (/tf) with ``(joint id, parent frame id,
    child frame id)`` in the model, the edges of
    :func:`~hybridtask.model.robot_terms.joint_transforms_function`."""

    fixed: tuple[FixedTransform, ...]
    moving: tuple[tuple[str, str], ...]
    edges: tuple[tuple[int, int, int], ...]


def _root(text: str) -> ElementTree.Element:
    """The root element of the text; what follows it is ignored, as the URDF parser does."""
    parser: ElementTree.XMLPullParser[ElementTree.Element] = ElementTree.XMLPullParser(
        events=("start", "end"))
    root: ElementTree.Element | None = None
    done = False
    with contextlib.suppress(ElementTree.ParseError):
        parser.feed(text.lstrip())
        parser.close()
    with contextlib.suppress(ElementTree.ParseError):
        for item in parser.read_events():  # (event, element) for these events
            event, element = cast(tuple[str, ElementTree.Element], item)
            root = element if root is None else root
            done = done or (event == "end" and element is root)
    if root is None or not done:
        raise ValueError("the URDF is not well-formed XML")
    return root


def urdf_joints(text: str) -> list[tuple[str, str, str]]:
    """``(joint, parent link, child link)`` of every joint of the URDF text, in its order."""
    root = _root(text)
    out = []
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is not None and child is not None:
            out.append((joint.get("name", ""), parent.get("link", ""), child.get("link", "")))
    return out


def _fixed(parent: str, child: str, pose: pin.SE3) -> FixedTransform:
    xyz = np.asarray(pose.translation, dtype=np.float64).tolist()
    xyzw = np.asarray(pin.Quaternion(pose.rotation).coeffs(), dtype=np.float64).tolist()
    return FixedTransform(parent, child, (xyz[0], xyz[1], xyz[2]),
                          (xyzw[0], xyzw[1], xyzw[2], xyzw[3]))


def frame_tree(model: pin.Model, text: str, frame: str, contact_id: int) -> FrameTree:
    """The tree of the placed ``model`` (base placement, locked joints held, C = frame
    ``contact_id``, a child of the URDF frame ``frame``) from its URDF ``text``."""
    joints = urdf_joints(text)
    children = {child for _, _, child in joints}
    link_names = {f.name for f in model.frames if f.type == pin.FrameType.BODY}

    def link(name: str) -> int:
        return model.getFrameId(name, pin.FrameType.BODY)

    roots = [name for _, name, _ in joints if name not in children]
    root = roots[0] if roots else next(f.name for f in model.frames
                                       if f.type == pin.FrameType.BODY)
    fixed = [_fixed(WORLD, root, model.frames[link(root)].placement)]
    moving: list[tuple[int, tuple[str, str], tuple[int, int, int]]] = []
    child_of = {}
    for name, parent, child in joints:
        child_of[name] = child
        P, C = link(parent), link(child)
        if model.existJointName(name):
            j = model.getJointId(name)
            moving.append((j, (child, parent), (j, P, C)))
        else:  # fixed, or locked (a fixed joint of the reduced model)
            placement = model.frames[P].placement.inverse() * model.frames[C].placement
            fixed.append(_fixed(parent, child, placement))
    contact = model.frames[contact_id]
    holder = frame if frame in link_names else child_of.get(frame)
    if holder is None:  # C on a frame that is no link nor URDF joint: in world
        fixed.append(_fixed(WORLD, contact.name, contact.placement))
    else:
        fixed.append(_fixed(holder, contact.name,
                            model.frames[link(holder)].placement.inverse() * contact.placement))
    moving.sort(key=lambda m: m[0])
    return FrameTree(tuple(fixed), tuple(m[1] for m in moving), tuple(m[2] for m in moving))
