"""The structure of an object's URDF, read when the task is read
(docs/task-format.md#environment-from-a-urdf).

Only what the task file's names and checks need: the links, the joints (type, parent, child,
``<dynamics>``) and where each is written, so a bad object is refused pointing into the URDF
(``file:line:column``). The tree is checked here: no floating or planar joint, no ``<mimic>``,
no link with two parents (URDF cannot express a closed loop), one root. Pinocchio builds the
model later (:mod:`hybridtask.model.urdf_environment`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

from hybridtask.errors import Location, TaskFileError
from hybridtask.inputs import read_input

__all__ = ["MAX_OBJECT_BYTES", "ObjectJoint", "ObjectStructure", "read_object_structure"]

MAX_OBJECT_BYTES = 8 << 20
MOVABLE = ("revolute", "continuous", "prismatic")
_REFUSED = {"floating": "6 free coordinates", "planar": "3 free coordinates"}
_DECLARATION = re.compile(r"<!(DOCTYPE|ENTITY)", re.IGNORECASE)


@dataclass(frozen=True)
class ObjectJoint:
    """A joint of the object's URDF and where it is written."""

    name: str
    type: str  # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    damping: float  # <dynamics damping> [N·m·s/rad, N·s/m]
    friction: float  # <dynamics friction> [N·m, N]
    location: Location

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE

    @property
    def unit(self) -> str:
        """``m`` for a prismatic joint, else ``rad``."""
        return "m" if self.type == "prismatic" else "rad"


@dataclass(frozen=True)
class ObjectStructure:
    """Links and joints of the object, in the file's order; ``text`` is the URDF itself."""

    path: Path
    text: str
    links: dict[str, Location]
    joints: dict[str, ObjectJoint]
    root: str

    @property
    def movable(self) -> list[str]:
        return [n for n, j in self.joints.items() if j.movable]

    def moves(self, link: str) -> bool:
        """Whether a movable joint lies between the root and ``link``."""
        parent_joint = {j.child: j for j in self.joints.values()}
        while link in parent_joint:
            joint = parent_joint[link]
            if joint.movable:
                return True
            link = joint.parent
        return False


def _number(text: str | None) -> float:
    try:
        value = float(text) if text is not None else 0.0
    except ValueError:
        return math.nan
    return value


def read_object_structure(path: Path, display: str, location: Location) -> ObjectStructure:
    """Read and check the object URDF at ``path`` (``display``: its name in messages);
    ``location`` is the task's ``environment.urdf``, blamed for an unreadable file."""
    raw = read_input(path, what="URDF file", limit=MAX_OBJECT_BYTES, location=location)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise TaskFileError(location, f"the URDF {path} is not valid UTF-8") from e
    if _DECLARATION.search(text):
        raise TaskFileError(location, f"URDF file {path}: a <!DOCTYPE or <!ENTITY declaration "
                            "is refused (a URDF needs none): remove it")
    parser = expat.ParserCreate()
    links: dict[str, Location] = {}
    joints: dict[str, ObjectJoint] = {}
    stack: list[str] = []
    current: dict[str, object] = {}

    def here() -> Location:
        return Location(display, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)

    def start(tag: str, attributes: dict[str, str]) -> None:
        depth = len(stack)
        stack.append(tag)
        if depth == 1 and tag == "link":
            links[attributes.get("name", "")] = here()
        elif depth == 1 and tag == "joint":
            current.clear()
            current.update(name=attributes.get("name", ""), type=attributes.get("type", ""),
                           location=here(), damping=0.0, friction=0.0, parent="", child="")
        elif depth == 2 and stack[1] == "joint":
            if tag in ("parent", "child"):
                current[tag] = attributes.get("link", "")
            elif tag == "dynamics":
                current["damping"] = _number(attributes.get("damping"))
                current["friction"] = _number(attributes.get("friction"))
            elif tag == "mimic":
                raise TaskFileError(here(), f"joint '{current['name']}' has a <mimic>: an "
                                    "object's joints are independent coordinates here; lock the "
                                    "joint (environment.locked) and remove the <mimic>")

    def end(tag: str) -> None:
        stack.pop()
        if len(stack) == 1 and tag == "joint":
            joint = ObjectJoint(**current)  # type: ignore[arg-type]
            _check_joint(joint, joints, path)
            joints[joint.name] = joint

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(text, True)
    except expat.ExpatError as e:
        raise TaskFileError(Location(display, e.lineno, e.offset + 1),
                            f"URDF file {path} is not well-formed XML: {e}") from e
    root = _root(links, joints, path, location)
    return ObjectStructure(path, text, links, joints, root)


def _check_joint(joint: ObjectJoint, seen: dict[str, ObjectJoint], path: Path) -> None:
    where = joint.location
    if joint.type in _REFUSED:
        raise TaskFileError(where, f"joint '{joint.name}' of {path} is {joint.type} "
                            f"({_REFUSED[joint.type]}): an object's joints must be revolute, "
                            "continuous, prismatic or fixed; place the object with "
                            "environment.placement instead of a free joint")
    if joint.type not in (*MOVABLE, "fixed"):
        raise TaskFileError(where, f"joint '{joint.name}' of {path} has type "
                            f"'{joint.type}'; expected revolute, continuous, prismatic or fixed")
    if joint.name in seen:
        raise TaskFileError(where, f"{path} has two joints named '{joint.name}'")
    for other in seen.values():
        if other.child == joint.child:
            raise TaskFileError(where, f"joint '{joint.name}' of {path} has child link "
                                f"'{joint.child}', already the child of joint '{other.name}' "
                                f"({other.location}): a link with two parents closes a "
                                "kinematic loop, which URDF cannot express and hybridtask does "
                                "not model; keep a tree (cut the loop at one joint)")
    for what in ("damping", "friction"):
        value = getattr(joint, what)
        if not (math.isfinite(value) and value >= 0.0):
            raise TaskFileError(where, f"joint '{joint.name}' of {path}: <dynamics {what}> "
                                "must be a finite number >= 0")


def _root(links: dict[str, Location], joints: dict[str, ObjectJoint], path: Path,
          location: Location) -> str:
    """The one link that is no joint's child (a tree: every link reached from it)."""
    for joint in joints.values():
        for end in (joint.parent, joint.child):
            if end not in links:
                raise TaskFileError(joint.location, f"joint '{joint.name}' of {path} names "
                                    f"link '{end}', which the URDF does not define")
    children = {j.child for j in joints.values()}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        what = ("every link is a child of a joint (a cycle)" if not roots
                else f"links {', '.join(roots)} are not connected")
        raise TaskFileError(location, f"URDF file {path} is not one tree: {what}")
    reached, todo = {roots[0]}, [roots[0]]
    while todo:
        link = todo.pop()
        for joint in joints.values():
            if joint.parent == link and joint.child not in reached:
                reached.add(joint.child)
                todo.append(joint.child)
    cut = [name for name in links if name not in reached]
    if cut:
        raise TaskFileError(location, f"URDF file {path} is not one tree: links "
                            f"{', '.join(cut)} form a closed loop, not reached from the root "
                            f"'{roots[0]}'")
    return roots[0]
