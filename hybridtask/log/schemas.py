"""JSON schemas (``encoding: jsonschema``) of the MCAP topics, built from the task's names.

Two schemas are Foxglove's well-known ones and keep their exact names so that Foxglove
recognises them: ``foxglove.JointStates`` (``/joint_states``) and ``foxglove.FrameTransforms``
(``/tf``). Their field layout follows Foxglove's published schemas (time as ``{sec, nsec}``,
``translation`` a Vector3, ``rotation`` a quaternion ``{x, y, z, w}``); they are written here
from that description, with every field we write required. The others are ours
(``hybridtask.*``): each names every property with its type so Foxglove can offer every
field for plotting.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = [
    "SCHEMA_NAMES",
    "TOPICS",
    "build_schemas",
    "named_values_schema",
]

# topic -> schema name, in the order channels are registered.
SCHEMA_NAMES: dict[str, str] = {
    "/joint_states": "foxglove.JointStates",
    "/tf": "foxglove.FrameTransforms",
    "/environment/state": "hybridtask.EnvironmentState",
    "/contact/wrench": "hybridtask.ContactWrench",
    "/contact/lambda": "hybridtask.ContactLambda",
    "/task/desired": "hybridtask.TaskDesired",
    "/checks": "hybridtask.Checks",
}
TOPICS: tuple[str, ...] = tuple(SCHEMA_NAMES)

Schema = dict[str, Any]


def _number(description: str) -> Schema:
    return {"type": "number", "description": description}


def _object(
    properties: dict[str, Schema], *, title: str | None = None, description: str = ""
) -> Schema:
    """A closed object: every property listed and required, nothing else allowed."""
    out: Schema = {}
    if title is not None:
        out["title"] = title
    if description:
        out["description"] = description
    out["type"] = "object"
    out["properties"] = properties
    out["required"] = list(properties)
    out["additionalProperties"] = False
    return out


def _time(description: str) -> Schema:
    return _object(
        {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        title="time",
        description=description,
    )


def _xyz(title: str, description: str, unit: str) -> Schema:
    return _object(
        {axis: _number(f"{axis} component [{unit}]") for axis in "xyz"},
        title=title,
        description=description,
    )


def named_values_schema(names: Sequence[str], description: str, unit: str = "") -> Schema:
    """An object with one number per name (e.g. ``{"s1": 0.2, "s2": -1.0}``)."""
    suffix = f" [{unit}]" if unit else ""
    return _object({n: _number(f"{n}{suffix}") for n in names}, description=description)


def _joint_states() -> Schema:
    joint = _object(
        {
            "name": {"type": "string", "description": "Joint name (as in the URDF)"},
            "position": _number("Joint position [rad or m]"),
            "velocity": _number("Joint velocity [rad/s or m/s]"),
            "acceleration": _number("Joint acceleration [rad/s² or m/s²]"),
            "effort": _number("Joint effort u, the commanded torque or force [N·m or N]"),
        },
        title="foxglove.JointState",
        description="State of one joint",
    )
    return _object(
        {
            "timestamp": _time("Time of the joint states (simulated time from the start)"),
            "joints": {"type": "array", "items": joint, "description": "Joint states"},
        },
        title="foxglove.JointStates",
        description="State of the robot's joints at one time",
    )


def _frame_transforms() -> Schema:
    transform = _object(
        {
            "timestamp": _time("Time of the transform"),
            "parent_frame_id": {"type": "string", "description": "Parent frame"},
            "child_frame_id": {"type": "string", "description": "Child frame"},
            "translation": _xyz(
                "foxglove.Vector3", "Origin of the child frame in the parent frame", "m"
            ),
            "rotation": _object(
                {c: _number(f"{c} component") for c in "xyzw"},
                title="foxglove.Quaternion",
                description="Orientation of the child frame in the parent frame",
            ),
        },
        title="foxglove.FrameTransform",
        description="Pose of a child frame in its parent frame",
    )
    return _object(
        {"transforms": {"type": "array", "items": transform, "description": "Transforms"}},
        title="foxglove.FrameTransforms",
        description="Frame transforms at one time",
    )


def build_schemas(
    *,
    coordinate_names: Sequence[str],
    active_names: Sequence[str],
    reaction_names: Sequence[str],
    desired_names: Sequence[str],
    check_names: Sequence[str],
) -> dict[str, Schema]:
    """topic -> JSON schema of its messages."""
    stamp = _time("Simulated time from the task's start")
    return {
        "/joint_states": _joint_states(),
        "/tf": _frame_transforms(),
        "/environment/state": _object(
            {
                "timestamp": stamp,
                "s": named_values_schema(coordinate_names, "Environment coordinates s"),
                "s_dot": named_values_schema(coordinate_names, "Their velocities ṡ"),
                "s_ddot": named_values_schema(coordinate_names, "Their accelerations s̈"),
            },
            title=SCHEMA_NAMES["/environment/state"],
            description="State of the environment's coordinates by name",
        ),
        "/contact/wrench": _object(
            {
                "timestamp": stamp,
                "frame_id": {"type": "string", "description": "Frame of the wrench"},
                "wrench": _object(
                    {
                        "force": _xyz("Vector3", "Force on the environment", "N"),
                        "torque": _xyz("Vector3", "Torque on the environment", "N·m"),
                    },
                    title="Wrench",
                ),
            },
            title=SCHEMA_NAMES["/contact/wrench"],
            description="Contact wrench (as geometry_msgs/WrenchStamped)",
        ),
        "/contact/lambda": _object(
            {
                "timestamp": stamp,
                "active": named_values_schema(active_names, "Active contact multipliers"),
                "reaction": named_values_schema(reaction_names, "Reaction multipliers"),
            },
            title=SCHEMA_NAMES["/contact/lambda"],
            description="Contact force multipliers by name",
        ),
        "/task/desired": _object(
            {
                "timestamp": stamp,
                "values": named_values_schema(desired_names, "Desired task values"),
            },
            title=SCHEMA_NAMES["/task/desired"],
            description="Desired values of the task (s_D, ṡ_D, force set-points, …)",
        ),
        "/checks": _object(
            {
                "timestamp": stamp,
                "values": named_values_schema(check_names, "Value of every check"),
            },
            title=SCHEMA_NAMES["/checks"],
            description="Value of every check at this sample",
        ),
    }
