"""MCAP output of a task (SPEC §11): JSON messages that Foxglove plots with no plugin.

Every sample writes one message on each topic, with log_time = publish_time = the
simulated time from the task's start in ns, ``round(t·1e9)`` (the output is reproducible:
no wall-clock time anywhere in the file). Messages are compact JSON
(``message_encoding: json``), each channel with a JSON schema (``encoding: jsonschema``).

Topics (schema in brackets):

- ``/joint_states`` (``foxglove.JointStates``): ``timestamp {sec, nsec}``; ``joints[]`` with
  ``name``, ``position`` q, ``velocity`` q̇, ``acceleration`` q̈, ``effort`` u.
- ``/tf`` (``foxglove.FrameTransforms``): ``transforms[]`` with ``timestamp`` (= log time),
  ``parent_frame_id``, ``child_frame_id``, ``translation {x,y,z}``, ``rotation {x,y,z,w}``.
- ``/environment/state`` (``hybridtask.EnvironmentState``): ``timestamp``; ``s``, ``s_dot``,
  ``s_ddot``, each coordinate name -> value.
- ``/contact/wrench`` (``hybridtask.ContactWrench``): ``timestamp``, ``frame_id`` "world",
  ``wrench {force {x,y,z}, torque {x,y,z}}`` as in geometry_msgs/WrenchStamped.
- ``/contact/lambda`` (``hybridtask.ContactLambda``): ``timestamp``; ``active`` and
  ``reaction``, each multiplier name -> value.
- ``/task/desired`` (``hybridtask.TaskDesired``): ``timestamp``; ``values`` name -> value
  (``s_D``, ``s_D_dot``, ``f_t``, …).
- ``/checks`` (``hybridtask.Checks``): ``timestamp``; ``values`` check name -> value.

At the end: the metadata record ``hybridtask.summary`` (key ``summary``: the whole summary as
JSON; keys ``passed`` and ``check.<name>`` = ``pass``/``fail`` when the summary has them),
the attachments (task file ``application/yaml``, URDF ``application/xml``), and the header's
``library`` naming hybridtask's and mcap's versions. Chunks are zstd-compressed, with chunk
and data-section CRCs. A NaN or inf is never written: it raises
:class:`~hybridtask.errors.NumericalError`.
"""

from hybridtask.log.reader import LogContents, log_arrays, read_log, summarize_log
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
    "summarize_log",
]
