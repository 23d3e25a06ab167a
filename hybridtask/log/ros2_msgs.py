"""The ROS 2 message definitions of the ``ros2`` log profile, as ``ros2 bag`` stores them.

The fields are those of ROS 2's own ``.msg`` files (builtin_interfaces, std_msgs,
geometry_msgs, sensor_msgs, tf2_msgs; comments left out). A schema's data is its complete
definition in the ``ros2msg`` encoding of rosbag2 (docs/message_definition_encoding.md in
ros2/rosbag2): the type's own definition first, then every type it depends on, depth first,
each once, after a line of 80 ``=`` and a line ``MSG: package/msg/Type``.
"""

from __future__ import annotations

import re
from functools import cache

__all__ = ["DEFINITIONS", "message_definition"]

DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/msg/String": "string data\n",
    "std_msgs/msg/MultiArrayDimension": "string label\nuint32 size\nuint32 stride\n",
    "std_msgs/msg/MultiArrayLayout": "MultiArrayDimension[] dim\nuint32 data_offset\n",
    "std_msgs/msg/Float64MultiArray": "MultiArrayLayout layout\nfloat64[] data\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/msg/TransformStamped": ("std_msgs/Header header\nstring child_frame_id\n"
                                           "Transform transform\n"),
    "geometry_msgs/msg/Wrench": "Vector3 force\nVector3 torque\n",
    "geometry_msgs/msg/WrenchStamped": "std_msgs/Header header\nWrench wrench\n",
    "sensor_msgs/msg/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\n"
                                   "float64[] velocity\nfloat64[] effort\n"),
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}

_DELIMITER = "=" * 80
_FIELD_TYPE = re.compile(r"^([A-Za-z][\w/]*?)(\[\d*\])?\s", re.MULTILINE)


def _dependencies(name: str) -> list[str]:
    """The message types ``name``'s fields have, in order of appearance (full names)."""
    package = name.split("/")[0]
    out = []
    for base, _ in _FIELD_TYPE.findall(DEFINITIONS[name]):
        if base.islower() and "/" not in base:  # a primitive type: int32, float64, string
            continue
        pkg, _, msg = base.rpartition("/")
        full = f"{pkg or package}/msg/{msg}"
        if full not in out:
            out.append(full)
    return out


@cache
def message_definition(name: str) -> str:
    """The complete ``ros2msg`` definition of ``name`` (``package/msg/Type``)."""
    order: list[str] = []

    def visit(type_name: str) -> None:
        for dep in _dependencies(type_name):
            if dep not in order:
                order.append(dep)
                visit(dep)

    visit(name)
    parts = [DEFINITIONS[name]]
    parts += [f"{_DELIMITER}\nMSG: {dep}\n{DEFINITIONS[dep]}" for dep in order]
    return "".join(parts)
