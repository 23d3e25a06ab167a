"""MCAP output of a task: protobuf messages that Foxglove plots with no plugin.

Every sample writes one message on each topic, with log_time = publish_time = the
simulated time from the task's start in ns, ``round(t·1e9)``, plus the writer's ``start_ns``
(``--start-time``; 0 by default: the output is reproducible, no wall-clock time anywhere in
the file). Messages are protobuf (``message_encoding:
protobuf``), each channel's schema a ``FileDescriptorSet`` (``encoding: protobuf``); the
topics, one class each, are in :mod:`hybridtask.log.topics`:

- ``/joint_states`` (Foxglove's ``foxglove.JointStates``): ``timestamp``; ``joints[]`` with
  ``name``, ``position`` q, ``velocity`` q̇, ``acceleration`` q̈, ``effort`` u.
- ``/tf`` (Foxglove's ``foxglove.FrameTransforms``): ``transforms[]`` with ``timestamp``
  (= log time), ``parent_frame_id``, ``child_frame_id``, ``translation {x,y,z}``,
  ``rotation {x,y,z,w}``: the URDF's moving joints, parent link → child link, and Γ(s)
  (docs/model.md#frames-in-the-log).
- ``/environment/state`` (``hybridtask.EnvironmentState``): ``timestamp``; ``s``, ``s_dot``,
  ``s_ddot``, each coordinate name -> value.
- ``/contact/wrench`` (``hybridtask.ContactWrench``): ``timestamp``, ``frame_id`` "world",
  ``wrench {force {x,y,z}, torque {x,y,z}}`` as in geometry_msgs/WrenchStamped.
- ``/contact/lambda`` (``hybridtask.ContactLambda``): ``timestamp``; ``active`` and
  ``reaction``, each multiplier name -> value.
- ``/task/desired`` (``hybridtask.TaskDesired``): ``timestamp``; ``values`` name -> value
  (``s_D``, ``s_D_dot``, ``f_t``, …).
- ``/checks`` (``hybridtask.Checks``): ``timestamp``; ``values`` check name -> value.

Names become field names by :func:`hybridtask.log.schemas.field_name` (``[A-Za-z0-9_]`` kept,
anything else ``_``: check ``constraint.pushing`` is the field ``values.constraint_pushing``).
The reader gives a timestamp as ``{sec, nsec}``.

Once at the start: ``/tf_static`` (``foxglove.FrameTransforms``: ``world`` → the root link,
the fixed and locked joints, C), ``/robot_description`` (the URDF) and
``/environment/description`` (JSON ``{"data": text}``, schema ``std_msgs/String``).

At the end: the metadata record ``hybridtask.summary`` (key ``summary``: the whole summary as
JSON; ``library``: hybridtask's and the Foxglove SDK's versions; keys ``passed`` and
``check.<name>`` = ``pass``/``fail`` when the summary has them) and the attachments (task file
``application/yaml``, URDF ``application/xml``). The header's profile is ``hybridtask``, its
library the SDK's. Chunks are zstd-compressed, with chunk, data-section, summary and attachment
CRCs. A NaN or inf is never written: it raises :class:`~hybridtask.errors.NumericalError`.
"""

from hybridtask.log.reader import LogContents, log_arrays, read_log, read_topic, summarize_log
from hybridtask.log.topics import TOPICS
from hybridtask.log.writer import SUMMARY_METADATA, McapLogWriter, default_library

# topic -> schema name, in the order channels are registered.
SCHEMA_NAMES: dict[str, str] = {t.topic: t.schema for t in TOPICS}

__all__ = [
    "SCHEMA_NAMES",
    "SUMMARY_METADATA",
    "TOPICS",
    "LogContents",
    "McapLogWriter",
    "default_library",
    "log_arrays",
    "read_log",
    "read_topic",
    "summarize_log",
]
