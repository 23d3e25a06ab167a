"""``layout``: a Foxglove layout of a task's log, built with the Foxglove SDK's layout classes.

A 3D panel (the URDF from ``/robot_description``, ``/tf``, ``/scene``), plots of s against
s_des, of λ against λ_des and of u per joint within its effort limit (the plot's y range),
and a table of ``/checks``. The JSON's first key, ``hybridtask``, is the generator mark
(:func:`hybridtask.outputs.written_by_hybridtask`); Foxglove ignores it on import.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

import foxglove.layouts as fl

from hybridtask import __version__
from hybridtask.log.scene import SceneTopic
from hybridtask.log.schemas import field_name
from hybridtask.model.system import ContactSystem, build_system
from hybridtask.outputs import atomic_write_bytes, make_folder, plan_output
from hybridtask.taskfile import load_task
from hybridtask.taskfile.spec import Task

__all__ = ["ROBOT_DESCRIPTION", "layout_json", "task_layout", "write_layout"]

ROBOT_DESCRIPTION = "/robot_description"  # the URDF's topic


Style = Literal["solid", "dashed", "dotted"]


def _plot(title: str, series: list[tuple[str, str, Style]], limit: float | None = None
          ) -> fl.PlotPanel:
    """A plot over time of ``(message path, label, line style)`` series, its y range
    [−limit, limit] if a limit is given."""
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label, line_style=style)
               for path, label, style in series], show_legend=True,
        min_y_value=None if limit is None else -limit, max_y_value=limit))


def _column(panels: list[fl.BasePanel]) -> fl.SplitContainer:
    return fl.SplitContainer(direction="column",
                             items=[fl.SplitItem(content=p) for p in panels])


def task_layout(system: ContactSystem) -> fl.Layout:
    """The layout of a task's log (the topics of :mod:`hybridtask.log`)."""
    env, robot = system.environment, system.robot
    three_d = fl.ThreeDeePanel(title="robot and environment", config=fl.ThreeDeeConfig(
        follow_tf="world",
        layers={"urdf": fl.BaseRendererUrdfLayerSettings(
            source_type="topic", topic=ROBOT_DESCRIPTION, label="robot")},
        topics={SceneTopic.topic: fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    s = _plot("s and s_des", [
        series for name in env.names for series in (
            (f"/environment/state.s.{field_name(name)}", name, "solid"),
            (f"/task/desired.values.{field_name(name)}", f"{name} desired", "dashed"))])
    lam = _plot("λ and λ_des [N, N·m]", [
        series for group, names in (("active", env.active_names),
                                    ("reaction", env.reaction_names))
        for name in names for series in (
            (f"/contact/lambda.{group}.{field_name(name)}", name, "solid"),
            (f"/task/desired.values.{field_name(name)}", f"{name} desired", "dashed"))])
    torques = [
        _plot(f"u {name} (limit ±{limit:g}) [N·m, N]",
              [(f"/joint_states.joints[{j}].effort", name, "solid")],
              limit=float(limit))
        for j, (name, limit) in enumerate(zip(robot.joint_names, robot.effort_limit,
                                              strict=True))]
    checks = fl.TablePanel(title="checks", config=fl.TableConfig(topic_path="/checks.values"))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=_column([three_d, checks])),
        fl.SplitItem(proportion=1, content=_column([s, lam])),
        fl.SplitItem(proportion=1, content=_column(list(torques))),
    ]))


def layout_json(system: ContactSystem) -> str:
    """The layout as JSON, its first key the generator mark ``hybridtask``."""
    layout = json.loads(task_layout(system).to_json())
    mark = f"layout of {system.task.name}, hybridtask {__version__}"
    return json.dumps({"hybridtask": mark, **layout}, indent=2, ensure_ascii=False) + "\n"


def write_layout(source: str | Path | Task, output: str | Path, *, force: bool = False
                 ) -> Path | None:
    """Write the layout of a task to ``output`` (atomically; never over an input, nor over a
    file hybridtask did not write unless ``force``; ``/dev/null`` writes nothing)."""
    task = source if isinstance(source, Task) else load_task(source)
    target = plan_output(output, task.input_files, force=force, what="layout")
    text = layout_json(build_system(task))
    if target is None:
        return None
    make_folder(target.path.parent, "layout")
    atomic_write_bytes(target, text.encode())
    return target.path
