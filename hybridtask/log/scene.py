"""``/scene`` (``foxglove.SceneUpdate``): the contact wrench as arrows, and the environment's
shapes, one message per sample.

At C's position Γ(s) (docs/model.md#pose-and-velocity): an arrow along the force f that the
robot applies on the environment, of length |f| × ``scene_scale.force`` [m/N]; one along the
torque, |m| × ``scene_scale.torque`` [m/(N·m)]; one along the desired force (compile: the
commanded F = Y_A λ_A + Y_R λ_R; simulate: Y_A λ_A,des + Y_R λ_R,des of the profiles), in
another colour. Then every shape of ``environment.scene`` (cylinder, cube, arrow), placed in
``world`` at s. All of it is one CasADi function of a sample (:class:`SceneGeometry`). Every
entity is in frame ``world``, stamped with the sample's time, with the id :data:`ARROWS` or
``environment_<i>``.
"""

from __future__ import annotations

import weakref
from collections.abc import Hashable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor import Descriptor
from numpy.typing import NDArray

from hybridtask.errors import TaskFileError
from hybridtask.log.schemas import OwnSchemas
from hybridtask.log.topics import Block, Names, Topic
from hybridtask.log.wire import Layout
from hybridtask.model import se3
from hybridtask.model.buffered import MappedFunction
from hybridtask.model.environment import EnvironmentModel, elementary_rotation
from hybridtask.taskfile.spec import SceneScale

__all__ = ["ARROWS", "SCENE_UPDATE", "Scene", "SceneGeometry", "SceneTopic", "desired_wrench",
           "scene_doubles", "scene_geometry", "scene_topic"]

Array = NDArray[np.float64]
SCENE_UPDATE: Descriptor = SceneUpdate.DESCRIPTOR

# The wrench arrows: entity id and colour (r, g, b, a)
ARROWS: tuple[tuple[str, tuple[float, float, float, float]], ...] = (
    ("contact_force", (0.9, 0.1, 0.1, 1.0)),
    ("contact_torque", (0.1, 0.3, 0.9, 1.0)),
    ("desired_force", (0.1, 0.75, 0.2, 0.6)),
)
SHAFT_DIAMETER = 0.01  # of the wrench arrows [m]
HEAD_DIAMETER = 0.02  # [m]
HEAD = 0.2  # the head's share of an arrow's length
_ARROW = 9  # doubles of a wrench arrow: pose (xyz, quaternion xyzw), shaft and head lengths
_POSE = 7  # doubles of a shape: its pose


@dataclass(frozen=True)
class Scene:
    """What ``/scene`` draws besides the numbers: the shapes' kinds, sizes [m] and colours."""

    shapes: tuple[tuple[str, tuple[float, ...], tuple[float, ...]], ...] = ()

    @property
    def width(self) -> int:
        """Doubles of a sample."""
        return _ARROW * len(ARROWS) + _POSE * len(self.shapes)


def _arrow(origin: ca.SX, vector: ca.SX, scale: ca.SX) -> ca.SX:
    """An arrow from ``origin`` (3) [m] along ``vector`` (3), of length |vector| × scale: pose
    (xyz, quaternion xyzw turning x onto the vector), shaft and head lengths [m] (9)."""
    norm = ca.sqrt(ca.dot(vector, vector))
    d = ca.if_else(norm > 0, vector / norm, ca.DM([1.0, 0.0, 0.0]))
    # the half-way quaternion (1 + x·d, x × d), normalised; d = −x: a half turn about z
    q = ca.if_else(d[0] <= -1.0 + 1e-12, ca.DM([0.0, 0.0, 1.0, 0.0]),
                   ca.vertcat(0.0, -d[2], d[1], 1.0 + d[0]))
    q = q / ca.sqrt(ca.dot(q, q))
    length = norm * scale
    return ca.vertcat(origin, q, (1.0 - HEAD) * length, HEAD * length)


class SceneGeometry:
    """The numbers of ``/scene`` as one CasADi function of a sample (the wrench arrows and
    the shapes of ``environment.scene`` in ``world``), evaluated a block of samples at a
    time; the environment's parameters p and the arrows' scales are its inputs."""

    def __init__(self, env: EnvironmentModel) -> None:
        spec = env.spec.scene
        self.scene = Scene(tuple((x.shape, x.size, x.color) for x in spec))
        self._p = env.p_values
        contact, F, F_desired = ca.SX.sym("contact", 3), ca.SX.sym("F", 6), ca.SX.sym("F_d", 3)
        scale = ca.SX.sym("scale", 2)  # force [m/N], torque [m/(N·m)]
        outputs = [_arrow(contact, F[:3], scale[0]), _arrow(contact, F[3:], scale[1]),
                   _arrow(contact, F_desired, scale[0])]
        for x in spec:
            R = ca.SX.eye(3)
            for rot in x.rotation:
                R = ca.mtimes(R, elementary_rotation(rot.axis, env.parse(rot.angle)))
            position = ca.vertcat(*[env.parse(e) for e in x.position])
            if ca.depends_on(ca.vertcat(position, ca.vec(R)), env.sdot_symbol):
                raise TaskFileError(x.location, "a scene shape's pose must not depend on rates")
            outputs += [position, se3.quaternion_of(R)]
        self._fn = MappedFunction(ca.Function(
            "scene_numbers", [ca.vertcat(env.s_symbol, env.p_symbol, contact, F, F_desired,
                                         scale)], [ca.densify(ca.vertcat(*outputs))]))

    def doubles(self, scale: SceneScale, s: Array, contact: Array, F: Array,
                F_desired: Array) -> Array:
        """The numbers of N samples, (N, :attr:`Scene.width`) (:func:`scene_doubles`)."""
        n = len(s)
        x = np.hstack((np.asarray(s, dtype=float), np.repeat(self._p[None], n, axis=0),
                       contact, F, F_desired[:, :3],
                       np.repeat([[scale.force, scale.torque]], n, axis=0)))
        return self._fn(x.T)


def desired_wrench(Y_A: Array, Y_R: Array, lambda_A: Array, lambda_R: Array) -> Array:
    """Y_A λ_A + Y_R λ_R (16), (8) at N samples: (N, 6) [N, N·m] of Y_A (N, 6, d),
    Y_R (N, 6, 6 − e), λ_A (N, d), λ_R (N, 6 − e)."""
    return (np.einsum("nij,nj->ni", Y_A, lambda_A)
            + np.einsum("nij,nj->ni", Y_R, lambda_R))


def scene_doubles(geometry: SceneGeometry, scale: SceneScale, s: Array, contact: Array,
                  F: Array, F_desired: Array) -> Array:
    """The numbers of ``/scene`` at N samples, (N, :attr:`Scene.width`): the force, torque
    and desired-force arrows at C's position ``contact`` (N, 3) [m] of the wrenches ``F``,
    ``F_desired`` (N, 6) [N, N·m] in world axes, then the shapes' poses at s (N, e)."""
    return geometry.doubles(scale, s, contact, F, F_desired)


def _pose(parent: Layout, first: int, label: str) -> Layout:
    """Field ``pose`` (``foxglove.Pose``) of ``parent``: values[first:first + 7]."""
    pose = parent.message("pose")
    for part, axes, offset in (("position", "xyz", 0), ("orientation", "xyzw", 3)):
        sub = pose.message(part)
        for i, axis in enumerate(axes):
            sub.double(axis, first + offset + i, f"{label}.pose.{part}.{axis}")
        pose.add(part, sub)
    return parent.add("pose", pose)


def _color(parent: Layout, rgba: tuple[float, ...]) -> Layout:
    color = parent.message("color")
    for name, value in zip("rgba", rgba, strict=True):
        color.constant(name, value)
    return parent.add("color", color)


def _vector(parent: Layout, name: str, xyz: tuple[float, ...]) -> Layout:
    vec = parent.message(name)
    for axis, value in zip("xyz", xyz, strict=True):
        vec.constant(axis, value)
    return parent.add(name, vec)


class SceneTopic(Topic):
    """``/scene`` (``foxglove.SceneUpdate``): the wrench arrows and the environment's shapes;
    its numbers are the block's ``scene`` (:func:`scene_doubles`)."""

    topic = "/scene"
    schema = SCENE_UPDATE.full_name

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def message_type(self, own: OwnSchemas) -> Descriptor:
        return SCENE_UPDATE

    def key(self, block: Block, stamp_size: int) -> Hashable:
        return stamp_size

    def doubles(self, block: Block) -> np.ndarray:
        if block.scene.shape[1:] != (self.scene.width,):
            raise ValueError(f"scene: expected {self.scene.width} numbers a sample, got an "
                             f"array of shape {block.scene.shape}")
        return block.scene

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        out = Layout(message)
        first = 1

        def entity(name: str) -> Layout:
            return (out.message("entities").timestamp("timestamp", stamp_size)
                    .string("frame_id", "world").string("id", name))

        for name, rgba in ARROWS:
            e = entity(name)
            arrow = _pose(e.message("arrows"), first, name)
            arrow.double("shaft_length", first + 7, f"{name}.shaft_length")
            arrow.constant("shaft_diameter", SHAFT_DIAMETER)
            arrow.double("head_length", first + 8, f"{name}.head_length")
            arrow.constant("head_diameter", HEAD_DIAMETER)
            out.add("entities", e.add("arrows", _color(arrow, rgba)))
            first += _ARROW
        for i, (shape, size, color) in enumerate(self.scene.shapes):
            name = f"environment_{i}"
            e = entity(name)
            field = {"cube": "cubes", "cylinder": "cylinders", "arrow": "arrows"}[shape]
            item = _pose(e.message(field), first, name)
            if shape == "arrow":
                item.constant("shaft_length", (1.0 - HEAD) * size[0])
                item.constant("shaft_diameter", size[1])
                item.constant("head_length", HEAD * size[0])
                item.constant("head_diameter", size[2])
            else:
                _vector(item, "size", size)
                if shape == "cylinder":
                    item.constant("bottom_scale", 1.0).constant("top_scale", 1.0)
            out.add("entities", e.add(field, _color(item, color)))
            first += _POSE
        return out


_GEOMETRIES: weakref.WeakKeyDictionary[EnvironmentModel, SceneGeometry] = (
    weakref.WeakKeyDictionary())


def scene_geometry(env: EnvironmentModel) -> SceneGeometry:
    """The :class:`SceneGeometry` of an environment (built once per model)."""
    geometry = _GEOMETRIES.get(env)
    if geometry is None:
        geometry = _GEOMETRIES[env] = SceneGeometry(env)
    return geometry


def scene_topic(env: EnvironmentModel) -> SceneTopic:
    """The ``/scene`` topic of an environment's shapes."""
    return SceneTopic(scene_geometry(env).scene)
