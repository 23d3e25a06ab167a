"""Draw docs/crank_scene.png: the crank task's 3D scene at one sample, headlessly.

Compiles tasks/crank_free_knob.yaml to a temporary MCAP log and draws, from that log, what
Foxglove's 3D panel shows: the robot's links (``RobotModel.link_poses_block`` of the logged q)
as a stick figure, the ``/scene`` shapes (disc, web, knob) and the arrows of the contact force,
torque and desired force at Γ(s). Run from the repository root:

    PYTHONPATH=$PWD python docs/make_scene.py [TIME_S]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hybridtask.commands.compile import compile_task
from hybridtask.log import read_topic
from hybridtask.model.system import build_system
from hybridtask.taskfile import load_task

ROOT = Path(__file__).resolve().parent.parent
TASK = ROOT / "tasks" / "crank_free_knob.yaml"
OUT = ROOT / "docs" / "crank_scene.png"


def _rotation(q: dict[str, float]) -> np.ndarray:
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _pose(item: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    p = item["pose"]["position"]
    return np.array([p["x"], p["y"], p["z"]]), _rotation(item["pose"]["orientation"])


def _rgba(item: dict[str, Any]) -> tuple[float, float, float, float]:
    c = item["color"]
    return c["r"], c["g"], c["b"], max(c["a"], 0.4)


def _cube(ax: Any, item: dict[str, Any]) -> None:
    centre, R = _pose(item)
    half = np.array([item["size"][a] for a in "xyz"]) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    points = centre + (corners * half) @ R.T
    for i in range(8):
        for j in range(i + 1, 8):
            if np.sum(corners[i] != corners[j]) == 1:
                ax.plot(*points[[i, j]].T, color=_rgba(item), lw=1.2)


def _cylinder(ax: Any, item: dict[str, Any]) -> None:
    centre, R = _pose(item)
    a, b, h = (item["size"][k] / 2 for k in "xyz")
    angle = np.linspace(0, 2 * np.pi, 60)
    for z in (-h, h):
        ring = np.stack((a * np.cos(angle), b * np.sin(angle), np.full_like(angle, z)), axis=1)
        ax.plot(*(centre + ring @ R.T).T, color=_rgba(item), lw=1.2)


def _arrow(ax: Any, item: dict[str, Any]) -> None:
    tail, R = _pose(item)
    length = item["shaft_length"] + item["head_length"]
    if length > 0:
        ax.quiver(*tail, *(R[:, 0] * length), color=_rgba(item), lw=2.0,
                  arrow_length_ratio=item["head_length"] / length)


def main(t: float = 1.5) -> None:
    task = load_task(TASK)
    system = build_system(task)
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "crank.mcap"
        compile_task(task, log)
        _, joints = read_topic(log, "/joint_states")
        _, scene = read_topic(log, "/scene")
    i = int(np.argmin([abs(ns * 1e-9 - t) for ns, _ in joints]))
    q = np.array([[j["position"] for j in joints[i][1]["joints"]]])
    positions, _ = system.robot.link_poses_block(q)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    links = positions[0]
    ax.plot(*links.T, "-o", color="0.25", lw=3, ms=4, label="robot links")
    for entity in scene[i][1]["entities"]:
        for item in entity["cubes"]:
            _cube(ax, item)
        for item in entity["cylinders"]:
            _cylinder(ax, item)
        for item in entity["arrows"]:
            _arrow(ax, item)
    ax.plot([], [], color=(0.9, 0.1, 0.1), lw=2, label="contact force f")
    ax.plot([], [], color=(0.1, 0.75, 0.2), lw=2, label="desired force")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    span = np.ptp(np.vstack((links, [[0, 0.45, 0.35]])), axis=0).max() / 2 + 0.1
    mid = (links.max(axis=0) + links.min(axis=0)) / 2
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
        setter(m - span, m + span)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=-35)
    ax.set_title(f"{task.name} at t = {joints[i][0] * 1e-9:.2f} s (/scene, links from q)")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(OUT, dpi=110, metadata={"Software": "hybridtask docs/make_scene.py"})
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:]))
