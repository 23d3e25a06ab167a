"""Task file -> typed :class:`~hybridtask.taskfile.spec.Task` (docs/task-format.md).

Loads the YAML (:mod:`.loader`), validates it (:mod:`.schema`), then builds the typed task
and runs the checks that need no robot or environment maths: names, counts, orders, files.
"""

from __future__ import annotations

import keyword
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from hybridtask.errors import Location, TaskFileError, UnknownNameError
from hybridtask.taskfile.expressions import RESERVED_NAMES, as_expr
from hybridtask.taskfile.loader import Document, FieldPath, load_document, load_text
from hybridtask.taskfile.names import check_expressions, force_names
from hybridtask.taskfile.numbers import NumberReader
from hybridtask.taskfile.profiles import build_profile
from hybridtask.taskfile.schema import validate_schema
from hybridtask.taskfile.spec import (
    ChecksSpec,
    ConstraintSpec,
    CoordinateSpec,
    EnvironmentSpec,
    Expr,
    FeedbackSpec,
    LagrangianSpec,
    ObjectSpec,
    PoseSpec,
    ProfileSpec,
    RedundancySpec,
    RobotSpec,
    Rotation,
    ScenePrimitive,
    SceneScale,
    SimulateSpec,
    Task,
    TaskSection,
    Transform,
    locked_name_key,
    locked_value_key,
)
from hybridtask.taskfile.units import force_units
from hybridtask.taskfile.urdf_object import ObjectStructure, read_object_structure

__all__ = ["MAX_COORDINATES", "load_task", "parse_document"]

MAX_COORDINATES = 6
_DEFAULT_RATE = 1000.0
_DEFAULT_KP, _DEFAULT_KD = 2500.0, 100.0
# fields of an environment from a URDF only
_OBJECT_FIELDS = ("frame", "offset", "placement", "locked", "rotation", "force",
                  "friction_velocity")
_LIMITS = {
    "effort": "effort_limit",
    "velocity": "velocity_limit",
    "lower": "position_lower",
    "upper": "position_upper",
}


def load_task(source: str | Path | Mapping[str, Any], *, base: str | Path = ".") -> Task:
    """Read, validate and type a task: a file's path, YAML text (a string with a line break),
    or a mapping (as ``yaml.safe_load`` gives). Text and mappings have no file: their relative
    paths (``robot.urdf``, CSV profiles) are relative to ``base``, and errors name
    ``<string>``/``<mapping>`` with the line and column in the text (of the mapping: as YAML)."""
    if isinstance(source, Mapping):
        text = yaml.safe_dump(dict(source), sort_keys=False, allow_unicode=True)
        document = load_text(text, Path(base) / "<mapping>")
    elif isinstance(source, str) and "\n" in source:
        document = load_text(source, Path(base) / "<string>")
    else:
        document = load_document(source)
    validate_schema(document)
    return parse_document(document)


def parse_document(doc: Document) -> Task:
    """Build the typed task from a schema-valid document."""
    task = _Parser(doc).task()
    check_expressions(task)
    force_units(task.environment)  # a column of force and moment entries needs its unit
    return task


class _Parser:
    """Builds the typed task from a schema-valid document."""

    def __init__(self, doc: Document) -> None:
        self.doc = doc
        self.base = doc.path.parent
        self.parameters: dict[str, float] = {}
        self.names: dict[str, str] = {}  # defined symbol -> what it is
        self.number = NumberReader(doc, self.names)

    # -- helpers -----------------------------------------------------------------------------
    def loc(self, path: FieldPath) -> Location:
        return self.doc.location(path)

    def key_loc(self, path: FieldPath) -> Location:
        return self.doc.key_location(path)

    def expr(self, path: FieldPath, value: Any) -> Expr:
        return as_expr(value, self.loc(path))

    def resolve(self, value: str) -> Path:
        """A path of the task file made absolute; its links are followed when it is read."""
        return (self.base / Path(value)).absolute()

    def define(self, path: FieldPath, name: str, kind: str) -> None:
        """Register a symbol; reject reserved names and collisions with earlier symbols."""
        where = self.key_loc(path)
        if not name.isidentifier() or keyword.iskeyword(name):
            raise TaskFileError(where, f"{kind} name '{name}' is not a valid identifier")
        if name in RESERVED_NAMES:
            raise TaskFileError(
                where,
                f"{kind} name '{name}' is reserved (a function or "
                "constant of the expression language)",
            )
        if name in self.names:
            raise TaskFileError(
                where, f"{kind} name '{name}' is already used by {self.names[name]}"
            )
        self.names[name] = f"the {kind} '{name}'"

    # -- sections ----------------------------------------------------------------------------
    def task(self) -> Task:
        data = self.doc.data
        if data.get("hybridtask") != 1 or isinstance(data.get("hybridtask"), bool):
            raise self.doc.error(("hybridtask",), "unsupported format version: expected 1")
        for name in data.get("parameters", {}):
            self.define(("parameters", name), name, "parameter")
        for name, value in data.get("parameters", {}).items():
            self.parameters[name] = self.number(("parameters", name), value)
        parameter_locations = {n: self.key_loc(("parameters", n)) for n in self.parameters}
        robot = self.robot(data["robot"])
        environment = self.environment(data["environment"])
        section = self.section(data.get("task", {}), environment)
        return Task(
            path=self.doc.path,
            name=data["name"],
            description=data.get("description", ""),
            parameters=self.parameters,
            parameter_locations=parameter_locations,
            robot=robot,
            environment=environment,
            task=section,
            checks=self.checks(data.get("checks", {})),
            source=self.doc.text,
            simulate=self.simulate(data.get("simulate", {})),
        )

    def transform(self, path: FieldPath, value: dict[str, Any] | None) -> Transform:
        value = value or {}
        xyz = self.number.vector((*path, "xyz"), value.get("xyz", [0.0, 0.0, 0.0]))
        rpy = self.number.vector((*path, "rpy"), value.get("rpy", [0.0, 0.0, 0.0]))
        return Transform(xyz, rpy)  # type: ignore[arg-type]

    def robot(self, data: dict[str, Any]) -> RobotSpec:
        p: FieldPath = ("robot",)
        fields = {
            "urdf": "urdf",
            "frame": "frame",
            "tool": "tool",
            "base": "base",
            "seed": "seed",
            "damping": "damping",
            "armature": "armature",
            "limits": "limits",
            "locked_joints": "locked_joints",
        }
        limits = data.get("limits", {})
        locations = {attr: self.loc((*p, key)) for key, attr in fields.items() if key in data}
        locations.update(
            {attr: self.loc((*p, "limits", key)) for key, attr in _LIMITS.items() if key in limits}
        )
        locked: dict[str, Expr] = {}
        for name, value in data.get("locked_joints", {}).items():
            path: FieldPath = (*p, "locked_joints", name)
            locations[locked_name_key(name)] = self.key_loc(path)
            locations[locked_value_key(name)] = self.loc(path)
            locked[name] = self.expr(path, value)
        return RobotSpec(
            urdf=self.resolve(data["urdf"]),
            frame=data["frame"],
            location=self.key_loc(p),
            tool=self.transform((*p, "tool"), data.get("tool")),
            base=self.transform((*p, "base"), data.get("base")),
            seed=self.number.vector((*p, "seed"), data.get("seed")),
            damping=self.number.vector((*p, "damping"), data.get("damping"), minimum=0.0),
            armature=self.number.vector((*p, "armature"), data.get("armature"), minimum=0.0),
            effort_limit=self.number.vector((*p, "limits", "effort"), limits.get("effort")),
            velocity_limit=self.number.vector((*p, "limits", "velocity"), limits.get("velocity")),
            position_lower=self.number.vector((*p, "limits", "lower"), limits.get("lower")),
            position_upper=self.number.vector((*p, "limits", "upper"), limits.get("upper")),
            locked_joints=locked,
            field_locations=locations,
        )

    def coordinates(self, group: str, data: dict[str, Any],
                    units: dict[str, str] | None = None) -> tuple[CoordinateSpec, ...]:
        """The coordinates of ``group``; ``units`` (an object's joints, by coordinate) makes
        ``initial`` optional (default 0, the URDF's zero) and gives the default units."""
        out = []
        for name, value in data.items():
            p: FieldPath = ("environment", group, name)
            if "initial" not in value and units is None:
                raise self.doc.error(p, "missing required field 'initial'", key=True)
            if name.endswith("_dot"):
                raise TaskFileError(
                    self.key_loc(p),
                    f"coordinate name '{name}' must not end in '_dot' (reserved for rates)",
                )
            self.define(p, name, "coordinate")
            self.define(p, f"{name}_dot", "rate")
            self.names[f"{name}_dot"] = f"the rate of coordinate '{name}'"
            velocity = value.get("velocity", 0)
            out.append(
                CoordinateSpec(
                    name=name,
                    initial=self.expr((*p, "initial") if "initial" in value else p,
                                      value.get("initial", 0)),
                    velocity=self.expr((*p, "velocity") if "velocity" in value else p, velocity),
                    location=self.key_loc(p),
                    unit=value.get("unit", (units or {}).get(name)),
                )
            )
        return tuple(out)

    def environment(self, data: dict[str, Any]) -> EnvironmentSpec:
        p: FieldPath = ("environment",)
        if "urdf" in data:
            return self.object_environment(data)
        for key in _OBJECT_FIELDS:
            if key in data:
                raise self.doc.error((*p, key), f"environment.{key} belongs to an environment "
                                     "from a URDF (environment.urdf); this one is written as "
                                     "expressions (pose, lagrangian)", key=True)
        for name, value in data.get("dynamic", {}).items():
            for key in ("joint", "damping", "friction"):
                if key in value:
                    raise self.doc.error((*p, "dynamic", name, key), f"'{key}' belongs to a "
                                         "coordinate of an object from a URDF "
                                         "(environment.urdf); here the lagrangian gives the "
                                         "dynamics", key=True)
        kinematic = self.coordinates("kinematic", data.get("kinematic", {}))
        dynamic = self.coordinates("dynamic", data.get("dynamic", {}))
        k, d = len(kinematic), len(dynamic)
        if k + d > MAX_COORDINATES:
            group = "dynamic" if d else "kinematic"
            raise self.doc.error(
                (*p, group),
                f"too many coordinates: e = k + d = {k} + {d} = {k + d}, at most {MAX_COORDINATES}",
            )
        pose = data["pose"]
        position = tuple(
            self.expr((*p, "pose", "position", i), v) for i, v in enumerate(pose["position"])
        )
        rotation = tuple(
            Rotation(axis, self.expr((*p, "pose", "rotation", i, axis), angle))
            for i, item in enumerate(pose.get("rotation", []))
            for axis, angle in item.items()
        )
        return EnvironmentSpec(
            kinematic=kinematic,
            dynamic=dynamic,
            pose=PoseSpec(position, rotation, self.key_loc((*p, "pose"))),  # type: ignore[arg-type]
            lagrangian=self.lagrangian(data, dynamic),
            **self.forces_and_weights(data, k, d),
        )

    def object_environment(self, data: dict[str, Any]) -> EnvironmentSpec:
        """An environment from an articulated object's URDF (docs/task-format.md)."""
        p: FieldPath = ("environment",)
        for key in ("pose", "lagrangian"):
            if key in data:
                raise self.doc.error((*p, key), f"environment.{key} cannot be given with "
                                     "environment.urdf: the object's URDF gives the pose and the "
                                     "dynamics (the hand's free rotations go in "
                                     "environment.rotation, extra forces in environment.force)",
                                     key=True)
        display = str(Path(self.doc.file).parent / data["urdf"])
        structure = read_object_structure(self.resolve(data["urdf"]), display,
                                          self.loc((*p, "urdf")))
        self.object_frame(data["frame"], structure)
        locked = self.object_locked(data.get("locked", {}), structure)
        joints = self.object_joints(data, structure, locked)
        units = {name: structure.joints[joint].unit for name, joint in joints.items()}
        dynamic_data = data.get("dynamic") or {name: {} for name in joints}
        kinematic = self.coordinates("kinematic", data.get("kinematic", {}))
        for name in dynamic_data:  # the defaults are the joints' names
            if not name.isidentifier() or keyword.iskeyword(name):
                raise TaskFileError(self.loc((*p, "urdf")), f"joint '{name}' of "
                                    f"{structure.path} is not a valid coordinate name: name it "
                                    f"in environment.dynamic, e.g. {{dynamic: {{my_name: "
                                    f"{{joint: {name}}}}}}}")
        dynamic = self.coordinates("dynamic", dynamic_data, units)
        k, d = len(kinematic), len(dynamic)
        if k + d > MAX_COORDINATES:
            raise self.doc.error((*p, "dynamic"), f"too many coordinates: e = k + d = {k} + {d}"
                                 f" = {k + d}, at most {MAX_COORDINATES}")
        rotation = tuple(
            Rotation(axis, self.expr((*p, "rotation", i, axis), angle))
            for i, item in enumerate(data.get("rotation", []))
            for axis, angle in item.items()
        )
        names = [c.name for c in dynamic]
        per_joint: dict[str, dict[str, Expr]] = {"damping": {}, "friction": {}}
        for name, value in dynamic_data.items():
            for what, exprs in per_joint.items():
                if what in value:
                    exprs[name] = self.expr((*p, "dynamic", name, what), value[what])
                elif (number := getattr(structure.joints[joints[name]], what)) != 0.0:
                    exprs[name] = Expr(repr(number), self.loc((*p, "urdf")))
        force = {}
        for name, value in data.get("force", {}).items():
            if name not in names:
                raise UnknownNameError(self.key_loc((*p, "force", name)), "dynamic coordinate",
                                       name, names)
            force[name] = self.expr((*p, "force", name), value)
        obj = ObjectSpec(
            urdf=self.resolve(data["urdf"]),
            frame=data["frame"],
            offset=self.expr_transform((*p, "offset"), data.get("offset")),
            placement=self.expr_transform((*p, "placement"), data.get("placement")),
            joints=joints,
            locked=locked,
            damping=per_joint["damping"],
            friction=per_joint["friction"],
            friction_velocity=self.expr((*p, "friction_velocity") if "friction_velocity" in data
                                        else (*p, "urdf"), data.get("friction_velocity", 0.01)),
            force=force,
            location=self.key_loc((*p, "urdf")),
            field_locations={key: self.loc((*p, key)) for key in data},
        )
        return EnvironmentSpec(
            kinematic=kinematic,
            dynamic=dynamic,
            pose=PoseSpec((), rotation, self.key_loc(p)),  # type: ignore[arg-type]
            lagrangian=None,
            **self.forces_and_weights(data, k, d),
            urdf=obj,
        )

    def object_frame(self, frame: str, structure: ObjectStructure) -> None:
        """The contact frame must be a link or joint of the object that a joint moves."""
        where = self.loc(("environment", "frame"))
        link = structure.joints[frame].child if frame in structure.joints else frame
        if link not in structure.links:
            raise UnknownNameError(where, "link or joint", frame,
                                   [*structure.links, *structure.joints])
        if not structure.moves(link):
            moving = [name for name in structure.links if structure.moves(name)]
            raise TaskFileError(where, f"the contact frame '{frame}' is fixed to the world (no "
                                f"movable joint between it and the root link "
                                f"'{structure.root}'): the hand would hold a fixed object. "
                                f"Choose a link the object's joints move "
                                f"({', '.join(moving) or 'none'}), or write a fixed contact as "
                                "an environment with pose and no dynamic coordinates")

    def object_locked(self, data: dict[str, Any], structure: ObjectStructure
                      ) -> dict[str, Expr]:
        locked = {}
        for name, value in data.items():
            path: FieldPath = ("environment", "locked", name)
            if name not in structure.joints or not structure.joints[name].movable:
                raise UnknownNameError(self.key_loc(path), "movable joint", name,
                                       structure.movable)
            locked[name] = self.expr(path, value)
        return locked

    def object_joints(self, data: dict[str, Any], structure: ObjectStructure,
                      locked: dict[str, Expr]) -> dict[str, str]:
        """The URDF joint of each dynamic coordinate: the ones named, else every movable
        joint not locked; every movable joint is one or the other."""
        p: FieldPath = ("environment", "dynamic")
        given = data.get("dynamic")
        if not given:
            joints = {name: name for name in structure.movable if name not in locked}
            if not joints:
                raise self.doc.error(("environment", "urdf"), f"{structure.path} has no movable "
                                     "joint that is not locked: an object needs a dynamic "
                                     "coordinate (d >= 1)")
            return joints
        joints = {}
        for name, value in given.items():
            joint = value.get("joint", name)
            where = self.loc((*p, name, "joint")) if "joint" in value else self.key_loc((*p, name))
            if joint not in structure.joints or not structure.joints[joint].movable:
                raise UnknownNameError(where, "movable joint", joint, structure.movable)
            if joint in locked:
                raise TaskFileError(where, f"joint '{joint}' is both dynamic and locked")
            if joint in joints.values():
                raise TaskFileError(where, f"joint '{joint}' is the joint of two coordinates")
            joints[name] = joint
        free = [j for j in structure.movable if j not in locked and j not in joints.values()]
        if free:
            raise self.doc.error(p, f"joint{'s' if len(free) > 1 else ''} {', '.join(free)} "
                                 f"of {structure.path} {'are' if len(free) > 1 else 'is'} "
                                 "neither dynamic nor locked: add each to environment.dynamic "
                                 "or hold it with environment.locked", key=True)
        return joints

    def expr_transform(self, path: FieldPath, value: dict[str, Any] | None
                       ) -> tuple[tuple[Expr, Expr, Expr], tuple[Expr, Expr, Expr]]:
        """xyz [m] and rpy [rad] as expressions of the parameters (default 0)."""
        value = value or {}
        out = []
        for key in ("xyz", "rpy"):
            items = value.get(key, [0, 0, 0])
            q: FieldPath = (*path, key) if key in value else path
            out.append(tuple(self.expr((*q, i) if key in value else q, v)
                             for i, v in enumerate(items)))
        return out[0], out[1]  # type: ignore[return-value]

    def scene_primitive(self, i: int, data: dict[str, Any]) -> ScenePrimitive:
        """``environment.scene[i]``: a shape drawn on ``/scene``."""
        p: FieldPath = ("environment", "scene", i)
        size = self.number.vector((*p, "size"), data.get("size", [0.1, 0.1, 0.1]), minimum=0.0)
        color = self.number.vector((*p, "color"), data.get("color", [0.6, 0.6, 0.6, 1.0]),
                                   minimum=0.0)
        return ScenePrimitive(
            shape=data["shape"],
            position=tuple(self.expr((*p, "position", j), v)  # type: ignore[arg-type]
                           for j, v in enumerate(data.get("position", [0, 0, 0]))),
            rotation=tuple(Rotation(axis, self.expr((*p, "rotation", j, axis), angle))
                           for j, item in enumerate(data.get("rotation", []))
                           for axis, angle in item.items()),
            size=size,  # type: ignore[arg-type]
            color=color,  # type: ignore[arg-type]
            location=self.key_loc(p))

    def scene_scale(self, data: dict[str, Any]) -> SceneScale:
        """``environment.scene_scale``: the arrows' lengths per N and per N·m [m/N, m/(N·m)]."""
        p: FieldPath = ("environment", "scene_scale")
        default = SceneScale()
        return SceneScale(
            force=self.number((*p, "force"), data.get("force", default.force), minimum=0.0),
            torque=self.number((*p, "torque"), data.get("torque", default.torque), minimum=0.0))

    def optional_expr(self, path: FieldPath, value: Any) -> Expr | None:
        return None if value is None else self.expr(path, value)

    def lagrangian(
        self, env: dict[str, Any], dynamic: tuple[CoordinateSpec, ...]
    ) -> LagrangianSpec | None:
        p: FieldPath = ("environment", "lagrangian")
        data = env.get("lagrangian")
        if data is None:
            if dynamic:
                raise self.doc.error(
                    p[:1],
                    "missing required field 'lagrangian' (required "
                    f"when there are dynamic coordinates, d = {len(dynamic)})",
                    key=True,
                )
            return None
        if not dynamic:
            raise self.doc.error(
                p, "a lagrangian is given but there are no dynamic coordinates (d = 0)", key=True
            )
        names = [c.name for c in dynamic]
        force = {}
        for name, value in data.get("force", {}).items():
            if name not in names:
                raise UnknownNameError(
                    self.key_loc((*p, "force", name)), "dynamic coordinate", name, names
                )
            force[name] = self.expr((*p, "force", name), value)
        return LagrangianSpec(
            kinetic=self.expr((*p, "kinetic"), data["kinetic"]),
            potential=self.expr(
                (*p, "potential") if "potential" in data else p, data.get("potential", 0)
            ),
            dissipation=self.expr(
                (*p, "dissipation") if "dissipation" in data else p, data.get("dissipation", 0)
            ),
            force=force,
            location=self.key_loc(p),
        )

    def forces_and_weights(self, data: dict[str, Any], k: int, d: int) -> dict[str, Any]:
        """The fields of :class:`EnvironmentSpec` both kinds of environment share: Y_R and Y_A
        columns, their units and locations, the weights W, the scene and the section's
        location."""
        p: FieldPath = ("environment",)
        weights = data.get("weights", {})
        columns = {**data.get("active", {}), **data.get("reaction", {})}
        return dict(
            reaction=self.wrenches(
                data, "reaction", MAX_COORDINATES - k - d, "6 - e reaction columns"
            ),
            active=self.wrenches(data, "active", d, "one active column per dynamic coordinate"),
            weight_linear=self.optional_expr((*p, "weights", "linear"), weights.get("linear")),
            weight_angular=self.optional_expr((*p, "weights", "angular"), weights.get("angular")),
            location=self.key_loc(p),
            force_units={name: c["unit"] for name, c in columns.items()
                         if isinstance(c, dict) and "unit" in c},
            column_locations={name: self.key_loc((*p, group, name)) for group in
                              ("active", "reaction") for name in data.get(group, {})},
            scene=tuple(self.scene_primitive(i, item)
                        for i, item in enumerate(data.get("scene", []))),
            scene_scale=self.scene_scale(data.get("scene_scale", {})),
        )

    def wrenches(
        self, env: dict[str, Any], group: str, expected: int, what: str
    ) -> dict[str, tuple[Expr, ...]] | None:
        p: FieldPath = ("environment", group)
        data = env.get(group)
        if data is None:
            return None
        if len(data) != expected:
            raise self.doc.error(
                p,
                f"expected {expected} {group} column"
                f"{'s' if expected != 1 else ''} ({what}), got {len(data)}",
            )
        out = {}
        for name, column in data.items():
            q: FieldPath = (*p, name, "direction") if isinstance(column, dict) else (*p, name)
            items = column["direction"] if isinstance(column, dict) else column
            out[name] = tuple(self.expr((*q, i), v) for i, v in enumerate(items))
        return out

    def force_names(self, env: EnvironmentSpec) -> list[str]:
        """Active then reaction component names (given or default); define them as symbols."""
        names: list[str] = []
        for group, group_names in zip(("active", "reaction"), force_names(env), strict=True):
            given = getattr(env, group) is not None
            for name in group_names:
                path: FieldPath = ("environment", group, name) if given else ("environment",)
                if not given and name in self.names:
                    raise TaskFileError(
                        self.key_loc(path),
                        f"the default {group} force name "
                        f"'{name}' is already used by {self.names[name]}; "
                        f"name the `{group}` columns or rename it",
                    )
                self.define(path, name, f"{group} force")
                names.append(name)
        return names

    def section(self, data: dict[str, Any], env: EnvironmentSpec) -> TaskSection:
        p: FieldPath = ("task",)
        coordinates = [c.name for c in (*env.kinematic, *env.dynamic)]
        forces = self.force_names(env)
        motion = self.profiles(data.get("motion", {}), "motion", coordinates, "coordinate")
        force = self.profiles(data.get("force", {}), "force", forces, "force component")
        gains = data.get("gains", {})
        red = data.get("redundancy", {})
        pr: FieldPath = (*p, "redundancy")
        redundancy = RedundancySpec(
            objective=red.get("objective", "min_torque"),
            posture=self.number.vector((*pr, "posture"), red.get("posture")),
            posture_kp=self.number((*pr, "kp"), red.get("kp", 50.0), minimum=0.0),
            posture_kd=self.number((*pr, "kd"), red.get("kd", 10.0), minimum=0.0),
            location=self.key_loc((*p, "redundancy")),
            posture_location=self.loc((*p, "redundancy", "posture")) if "posture" in red else None,
        )
        duration = data.get("duration")
        feedback = data.get("feedback", {})
        return TaskSection(
            rate=self.number((*p, "rate"), data.get("rate", _DEFAULT_RATE), above=0.0),
            duration=None if duration is None else self.number((*p, "duration"), duration,
                                                                above=0.0),
            motion=motion,
            force=force,
            redundancy=redundancy,
            kp=self.number((*p, "gains", "kp"), gains.get("kp", _DEFAULT_KP), minimum=0.0),
            kd=self.number((*p, "gains", "kd"), gains.get("kd", _DEFAULT_KD), minimum=0.0),
            location=self.key_loc(p),
            timing_location=self.loc((*p, "rate")) if "rate" in data else self.key_loc(p),
            feedback=self.feedback(feedback),
        )

    def feedback(self, data: dict[str, Any]) -> FeedbackSpec:
        """The hybrid controller's gains; ``bandwidth`` ω [rad/s] stands for kp = ω², kd = 2ω."""
        p: FieldPath = ("task", "feedback")
        gains = {k: self.number((*p, k), v, minimum=0.0) for k, v in data.items()
                 if k != "bandwidth"}
        if "bandwidth" in data:
            both = [k for k in ("kp", "kd") if k in data]
            if both:
                raise self.doc.error((*p, both[0]), "give either bandwidth or "
                                     "kp and kd, not both (bandwidth ω sets kp = ω², kd = 2ω)",
                                     key=True)
            omega = self.number((*p, "bandwidth"), data["bandwidth"], above=0.0)
            gains.update(kp=omega**2, kd=2.0 * omega)
        return FeedbackSpec(**gains)

    def simulate(self, data: dict[str, Any]) -> SimulateSpec:
        """simulate's defaults; a perturbed parameter must be one of the task's."""
        perturbation: dict[str, dict[str, float]] = {}
        for group in ("set", "scale"):
            perturbation[group] = {}
            for name, value in data.get(group, {}).items():
                if name not in self.parameters:
                    raise UnknownNameError(self.key_loc(("simulate", group, name)), "parameter",
                                           name, self.parameters)
                perturbation[group][name] = self.number(("simulate", group, name), value)
        damping = data.get("damping_scale")
        substeps = data.get("substeps")
        return SimulateSpec(controller=data.get("controller"), set=perturbation["set"],
                            scale=perturbation["scale"],
                            damping_scale=None if damping is None else self.number(
                                ("simulate", "damping_scale"), damping, minimum=0.0),
                            substeps=None if substeps is None else int(substeps))

    def profiles(
        self, data: dict[str, Any], group: str, valid: list[str], kind: str
    ) -> dict[str, ProfileSpec]:
        out = {}
        for name, value in data.items():
            path: FieldPath = ("task", group, name)
            if name not in valid:
                raise UnknownNameError(self.key_loc(path), kind, name, valid)
            out[name] = build_profile(self.doc, path, name, value, self.number)
        return out

    def checks(self, data: dict[str, Any]) -> ChecksSpec:
        p: FieldPath = ("checks",)
        tolerances = {name: self.number((*p, "tolerances", name), v, minimum=0.0)
                      for name, v in data.get("tolerances", {}).items()}
        constraints: list[ConstraintSpec] = []
        seen: dict[str, int] = {}
        for i, item in enumerate(data.get("constraints", [])):
            path: FieldPath = (*p, "constraints", i)
            name = item["name"]
            if name in seen:
                raise self.doc.error(
                    (*path, "name"),
                    f"duplicate constraint name '{name}' "
                    f"(first at checks.constraints[{seen[name]}])",
                )
            seen[name] = i
            constraints.append(
                ConstraintSpec(name, self.expr((*path, "expr"), item["expr"]), self.loc(path))
            )
        return ChecksSpec(
            tolerances=tolerances,
            tolerance_locations={n: self.key_loc((*p, "tolerances", n)) for n in tolerances},
            torque_limits=bool(data.get("torque_limits", True)),
            constraints=tuple(constraints),
        )
