"""The MCAP topics: one class each, with its name, its schema and the message of a sample.

:data:`TOPICS` is the registry the writer iterates, in the order channels are registered:
adding a topic is adding a class here. A topic gives

- ``topic`` and ``schema`` (the schema's name; its message type comes from
  :mod:`hybridtask.log.schemas`);
- ``doubles(sample)``: the numbers it logs, in a fixed order;
- ``layout(message, names, sample, stamp_size)``: where each number goes in the message (a
  :class:`~hybridtask.log.wire.Layout`), built once per layout ``key`` (the timestamp's size,
  and for ``/tf`` the frames).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, ClassVar

from google.protobuf.descriptor import Descriptor

from hybridtask.log.schemas import FRAME_TRANSFORMS, JOINT_STATES, OwnSchemas
from hybridtask.log.wire import Layout

__all__ = ["TOPICS", "Names", "Sample", "Topic"]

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
class Sample:
    """One sample's numbers (Python floats or numpy scalars), their counts checked.

    ``frames``: ``(child, parent)`` of every transform; ``poses``: their position xyz and
    quaternion xyzw, 7 numbers a frame, in the same order.
    """

    q: list[Any]
    qdot: list[Any]
    qddot: list[Any]
    u: list[Any]
    frames: tuple[tuple[str, str], ...]
    poses: list[Any]
    s: list[Any]
    sdot: list[Any]
    sddot: list[Any]
    wrench6: list[Any]
    lambda_A: list[Any]
    lambda_R: list[Any]
    desired: list[Any]
    checks: list[Any]


class Topic:
    """A topic: its name, its schema and the message it builds from a sample."""

    topic: ClassVar[str]
    schema: ClassVar[str]

    def message_type(self, own: OwnSchemas) -> Descriptor:
        """The protobuf message type of the schema."""
        return own[self.schema]

    def key(self, sample: Sample, stamp_size: int) -> Hashable:
        """What the layout depends on besides the names: the timestamp's size [bytes]."""
        return stamp_size

    def doubles(self, sample: Sample) -> list[Any]:
        raise NotImplementedError

    def layout(self, message: Descriptor, names: Names, sample: Sample,
               stamp_size: int) -> Layout:
        raise NotImplementedError


class JointStatesTopic(Topic):
    """``/joint_states`` (``foxglove.JointStates``): q [rad, m], q̇, q̈ and the effort u
    [N·m, N] of every joint, by name."""

    topic = "/joint_states"
    schema = JOINT_STATES.full_name

    def message_type(self, own: OwnSchemas) -> Descriptor:
        return JOINT_STATES

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.q + sample.qdot + sample.qddot + sample.u

    def layout(self, message: Descriptor, names: Names, sample: Sample,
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

    def key(self, sample: Sample, stamp_size: int) -> Hashable:
        return stamp_size, sample.frames

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.poses

    def layout(self, message: Descriptor, names: Names, sample: Sample,
               stamp_size: int) -> Layout:
        out = Layout(message)
        for k, (child, parent) in enumerate(sample.frames):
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

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.s + sample.sdot + sample.sddot

    def layout(self, message: Descriptor, names: Names, sample: Sample,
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

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.wrench6

    def layout(self, message: Descriptor, names: Names, sample: Sample,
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

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.lambda_A + sample.lambda_R

    def layout(self, message: Descriptor, names: Names, sample: Sample,
               stamp_size: int) -> Layout:
        return (Layout(message).timestamp("timestamp", stamp_size)
                .doubles("active", names.active, 1)
                .doubles("reaction", names.reaction, 1 + len(names.active)))


class TaskDesiredTopic(Topic):
    """``/task/desired`` (``hybridtask.TaskDesired``): the desired values by name (s_D,
    ṡ_D, force set-points, …)."""

    topic = "/task/desired"
    schema = "hybridtask.TaskDesired"

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.desired

    def layout(self, message: Descriptor, names: Names, sample: Sample,
               stamp_size: int) -> Layout:
        return Layout(message).timestamp("timestamp", stamp_size).doubles(
            "values", names.desired, 1)


class ChecksTopic(Topic):
    """``/checks`` (``hybridtask.Checks``): the value of every check at the sample."""

    topic = "/checks"
    schema = "hybridtask.Checks"

    def doubles(self, sample: Sample) -> list[Any]:
        return sample.checks

    def layout(self, message: Descriptor, names: Names, sample: Sample,
               stamp_size: int) -> Layout:
        return Layout(message).timestamp("timestamp", stamp_size).doubles(
            "values", names.checks, 1)


TOPICS: tuple[Topic, ...] = (
    JointStatesTopic(), FrameTransformsTopic(), EnvironmentStateTopic(), ContactWrenchTopic(),
    ContactLambdaTopic(), TaskDesiredTopic(), ChecksTopic(),
)
