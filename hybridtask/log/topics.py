"""The MCAP topics: one class each, with its name, its schema and the message of a sample.

:data:`TOPICS` is the registry the writer iterates, in the order channels are registered:
adding a topic is adding a class here. A topic gives

- ``topic`` and ``schema`` (the schema's name; its message type comes from
  :mod:`hybridtask.log.schemas`);
- ``doubles(block)``: the numbers it logs for a block of samples, one row per sample, in a
  fixed order;
- ``layout(message, names, block, stamp_size)``: where each number goes in the message (a
  :class:`~hybridtask.log.wire.Layout`), built once per layout ``key`` (the timestamp's size,
  and for ``/tf`` the frames).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from google.protobuf.descriptor import Descriptor

from hybridtask.log.schemas import FRAME_TRANSFORMS, JOINT_STATES, OwnSchemas
from hybridtask.log.wire import Layout

__all__ = ["TOPICS", "Block", "Names", "Topic"]

_JOINT_FIELDS = ("position", "velocity", "acceleration", "effort")
_AXES = ("x", "y", "z")
_QUATERNION = ("x", "y", "z", "w")


@dataclass(frozen=True)
class Names:
    """The field names of a log (mapped by :func:`~hybridtask.log.schemas.field_name`), and
    the joints' names as they are (``foxglove.JointState.name`` is a string)."""

    joints: tuple[str, ...]
    coordinates: tuple[str, ...]
    active: tuple[str, ...]
    reaction: tuple[str, ...]
    desired: tuple[str, ...]
    checks: tuple[str, ...]


@dataclass(slots=True)
class Block:
    """The numbers of N samples, one row per sample (float64 arrays, their shapes checked).

    ``frames``: ``(child, parent)`` of every transform; ``poses``: (N, 7·frames), their
    position xyz [m] and quaternion xyzw, 7 numbers a frame, in the same order; ``scene``:
    the numbers of ``/scene`` (:func:`hybridtask.log.scene.scene_doubles`), if it is logged.
    """

    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    u: np.ndarray
    frames: tuple[tuple[str, str], ...]
    poses: np.ndarray
    s: np.ndarray
    sdot: np.ndarray
    sddot: np.ndarray
    wrench6: np.ndarray
    lambda_A: np.ndarray
    lambda_R: np.ndarray
    desired: np.ndarray
    checks: np.ndarray
    scene: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))

    @classmethod
    def static(cls, frames: tuple[tuple[str, str], ...], poses: np.ndarray) -> Block:
        """One sample of only transforms (``/tf_static``): no joints, coordinates or checks."""
        empty = np.zeros((1, 0))
        return cls(empty, empty, empty, empty, frames, poses, empty, empty, empty,
                   np.zeros((1, 6)), empty, empty, empty, empty)

    def rows(self, rows: slice) -> Block:
        """The samples ``rows`` of the block."""
        return Block(
            q=self.q[rows], qdot=self.qdot[rows], qddot=self.qddot[rows], u=self.u[rows],
            frames=self.frames, poses=self.poses[rows], s=self.s[rows], sdot=self.sdot[rows],
            sddot=self.sddot[rows], wrench6=self.wrench6[rows], lambda_A=self.lambda_A[rows],
            lambda_R=self.lambda_R[rows], desired=self.desired[rows], checks=self.checks[rows],
            scene=self.scene[rows])


class Topic:
    """A topic: its name, its schema and the messages it builds from a block of samples."""

    topic: ClassVar[str]
    schema: ClassVar[str]

    def message_type(self, own: OwnSchemas) -> Descriptor:
        """The protobuf message type of the schema."""
        return own[self.schema]

    def key(self, block: Block, stamp_size: int) -> Hashable:
        """What the layout depends on besides the names: the timestamp's size [bytes]."""
        return stamp_size

    def doubles(self, block: Block) -> np.ndarray:
        raise NotImplementedError

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        raise NotImplementedError


class JointStatesTopic(Topic):
    """``/joint_states`` (``foxglove.JointStates``): q [rad, m], q̇, q̈ and the effort u
    [N·m, N] of every joint, by name."""

    topic = "/joint_states"
    schema = JOINT_STATES.full_name

    def message_type(self, own: OwnSchemas) -> Descriptor:
        return JOINT_STATES

    def doubles(self, block: Block) -> np.ndarray:
        return np.concatenate((block.q, block.qdot, block.qddot, block.u), axis=1)

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        out = Layout(message).timestamp("timestamp", stamp_size)
        n = len(names.joints)
        for j, name in enumerate(names.joints):
            joint = out.message("joints").string("name", name)
            for k, f in enumerate(_JOINT_FIELDS):
                joint.double(f, 1 + k * n + j, f"joints[{name}].{f}")
            out.add("joints", joint)
        return out


class FrameTransformsTopic(Topic):
    """``/tf`` (``foxglove.FrameTransforms``): every link, C and Γ(s) in its parent frame,
    translation [m] and rotation (quaternion), each stamped with the sample's time."""

    topic = "/tf"
    schema = FRAME_TRANSFORMS.full_name

    def message_type(self, own: OwnSchemas) -> Descriptor:
        return FRAME_TRANSFORMS

    def key(self, block: Block, stamp_size: int) -> Hashable:
        return stamp_size, block.frames

    def doubles(self, block: Block) -> np.ndarray:
        return block.poses

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        out = Layout(message)
        for k, (child, parent) in enumerate(block.frames):
            tf = (out.message("transforms").timestamp("timestamp", stamp_size)
                  .string("parent_frame_id", parent).string("child_frame_id", child))
            first = 1 + 7 * k
            translation = tf.message("translation")
            for i, axis in enumerate(_AXES):
                translation.double(axis, first + i, f"transforms[{child}].translation.{axis}")
            rotation = tf.message("rotation")
            for i, c in enumerate(_QUATERNION):
                rotation.double(c, first + 3 + i, f"transforms[{child}].rotation.{c}")
            out.add("transforms", tf.add("translation", translation).add("rotation", rotation))
        return out


class EnvironmentStateTopic(Topic):
    """``/environment/state`` (``hybridtask.EnvironmentState``): s, ṡ, s̈ by coordinate."""

    topic = "/environment/state"
    schema = "hybridtask.EnvironmentState"

    def doubles(self, block: Block) -> np.ndarray:
        return np.concatenate((block.s, block.sdot, block.sddot), axis=1)

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        e = len(names.coordinates)
        out = Layout(message).timestamp("timestamp", stamp_size)
        for i, f in enumerate(("s", "s_dot", "s_ddot")):
            out.doubles(f, names.coordinates, 1 + i * e)
        return out


class ContactWrenchTopic(Topic):
    """``/contact/wrench`` (``hybridtask.ContactWrench``): the contact wrench in ``world``,
    force [N] and torque [N·m] (as geometry_msgs/WrenchStamped)."""

    topic = "/contact/wrench"
    schema = "hybridtask.ContactWrench"

    def doubles(self, block: Block) -> np.ndarray:
        return block.wrench6

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        out = Layout(message).timestamp("timestamp", stamp_size).string("frame_id", "world")
        wrench = out.message("wrench")
        for k, part in enumerate(("force", "torque")):
            vec = wrench.message(part)
            for i, axis in enumerate(_AXES):
                vec.double(axis, 1 + 3 * k + i, f"wrench.{part}.{axis}")
            wrench.add(part, vec)
        return out.add("wrench", wrench)


class ContactLambdaTopic(Topic):
    """``/contact/lambda`` (``hybridtask.ContactLambda``): the active and reaction
    multipliers λ_A, λ_R by name [N, N·m]."""

    topic = "/contact/lambda"
    schema = "hybridtask.ContactLambda"

    def doubles(self, block: Block) -> np.ndarray:
        return np.concatenate((block.lambda_A, block.lambda_R), axis=1)

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        return (Layout(message).timestamp("timestamp", stamp_size)
                .doubles("active", names.active, 1)
                .doubles("reaction", names.reaction, 1 + len(names.active)))


class TaskDesiredTopic(Topic):
    """``/task/desired`` (``hybridtask.TaskDesired``): the desired values by name (s_D,
    ṡ_D, force set-points, …)."""

    topic = "/task/desired"
    schema = "hybridtask.TaskDesired"

    def doubles(self, block: Block) -> np.ndarray:
        return block.desired

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        return Layout(message).timestamp("timestamp", stamp_size).doubles(
            "values", names.desired, 1)


class ChecksTopic(Topic):
    """``/checks`` (``hybridtask.Checks``): the value of every check at the sample."""

    topic = "/checks"
    schema = "hybridtask.Checks"

    def doubles(self, block: Block) -> np.ndarray:
        return block.checks

    def layout(self, message: Descriptor, names: Names, block: Block,
               stamp_size: int) -> Layout:
        return Layout(message).timestamp("timestamp", stamp_size).doubles(
            "values", names.checks, 1)


TOPICS: tuple[Topic, ...] = (
    JointStatesTopic(), FrameTransformsTopic(), EnvironmentStateTopic(), ContactWrenchTopic(),
    ContactLambdaTopic(), TaskDesiredTopic(), ChecksTopic(),
)
