"""``/scene`` (foxglove.SceneUpdate) and ``hybridtask layout``: the layout references only
topics and message paths of a compiled log; the scene's arrows are the contact wrench at Γ(s).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hybridtask.cli import app
from hybridtask.commands.compile import compile_task
from hybridtask.commands.layout import ROBOT_DESCRIPTION, write_layout
from hybridtask.log import read_log, read_topic
from hybridtask.log.scene import HEAD
from hybridtask.outputs import written_by_hybridtask
from hybridtask.taskfile import load_task

CRANK = Path(__file__).parent / "data" / "compile_cli" / "crank_short.yaml"


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("scene")
    log, layout = folder / "crank.mcap", folder / "crank.layout.json"
    assert compile_task(CRANK, log).passed
    assert write_layout(CRANK, layout) == layout
    return log, layout


def _references(node: Any) -> list[str]:
    """Every topic or message path a layout's panels name."""
    out: list[str] = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("value", "topicPath", "topic") and isinstance(value, str):
                out.append(value)
            elif key == "topics" and isinstance(value, dict):
                out += list(value)
            out += _references(value)
    elif isinstance(node, list):
        for value in node:
            out += _references(value)
    return out


def _split(reference: str, topics: list[str]) -> tuple[str, str]:
    """(topic, field path without indices) of a message path."""
    topic = max((t for t in topics if reference == t or reference.startswith(f"{t}.")),
                key=len, default=reference)
    return topic, re.sub(r"\[[^\]]*\]", "", reference[len(topic) + 1:])


def test_layout_references_exist_in_the_log(compiled: tuple[Path, Path]) -> None:
    log, layout = compiled
    contents = read_log(log)
    refs = _references(json.loads(layout.read_text()))
    assert any(r.startswith("/joint_states.joints[5].effort") for r in refs)
    assert "/scene" in refs and "/checks.values" in refs
    topics = list(contents.topics)
    for ref in refs:
        if ref == ROBOT_DESCRIPTION:
            continue  # test_layout_robot_description
        topic, path = _split(ref, topics)
        assert topic in contents.topics, ref
        fields = contents.fields[topic]
        assert not path or path in fields or any(f.startswith(f"{path}.") for f in fields), ref
    assert {"s.s_D", "s.s_K"} <= set(contents.fields["/environment/state"])
    plotted = {_split(r, topics)[1] for r in refs if r.startswith("/task/desired.")}
    assert plotted == {"values.s_D", "values.s_K", "values.f_t", "values.f_b", "values.f_c",
                       "values.m_y0", "values.m_z0"}


def test_layout_robot_description(compiled: tuple[Path, Path]) -> None:
    assert ROBOT_DESCRIPTION in read_log(compiled[0]).topics


def _vector(v: dict[str, float]) -> np.ndarray:
    return np.array([v["x"], v["y"], v["z"]])


def _x_axis(q: dict[str, float]) -> np.ndarray:
    """The image of x under the quaternion q."""
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])


def test_scene_arrows_are_the_contact_wrench_at_gamma(compiled: tuple[Path, Path]) -> None:
    log, _ = compiled
    task = load_task(CRANK)
    scale = task.environment.scene_scale
    p = task.parameters
    _, scene = read_topic(log, "/scene")
    _, wrench = read_topic(log, "/contact/wrench")
    _, state = read_topic(log, "/environment/state")
    assert len(scene) == len(wrench) == 1001
    for i in (0, 250, 640, 1000):
        assert scene[i][0] == wrench[i][0] == state[i][0]
        entities = {e["id"]: e for e in scene[i][1]["entities"]}
        assert list(entities) == ["contact_force", "contact_torque", "desired_force",
                                  "environment_0", "environment_1", "environment_2"]
        s_D = state[i][1]["s"]["s_D"]
        gamma = np.array([0.0, p["y_A"] + p["r"] * np.cos(s_D), p["z_A"] + p["r"] * np.sin(s_D)])
        w = wrench[i][1]["wrench"]
        for name, part, per in (("contact_force", "force", scale.force),
                                ("contact_torque", "torque", scale.torque)):
            (arrow,) = entities[name]["arrows"]
            vec = _vector(w[part])
            length = arrow["shaft_length"] + arrow["head_length"]
            assert length == pytest.approx(np.linalg.norm(vec) * per, rel=1e-12, abs=1e-15)
            assert arrow["head_length"] == pytest.approx(HEAD * length, rel=1e-12, abs=1e-15)
            np.testing.assert_allclose(_vector(arrow["pose"]["position"]), gamma, atol=1e-9)
            if np.linalg.norm(vec) > 1e-6:
                np.testing.assert_allclose(_x_axis(arrow["pose"]["orientation"]),
                                           vec / np.linalg.norm(vec), atol=1e-12)
        assert np.linalg.norm(_vector(w["force"])) > 0.1
        (knob,) = entities["environment_2"]["cylinders"]  # the knob, placed at Γ(s)
        np.testing.assert_allclose(_vector(knob["pose"]["position"]), gamma, atol=1e-12)
        assert _vector(knob["size"]).tolist() == [0.025, 0.025, 0.03]
        np.testing.assert_allclose(_x_axis(knob["pose"]["orientation"]), [0, 0, -1], atol=1e-12)


def test_layout_cli_output_rules(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "crank.json"
    assert runner.invoke(app, ["layout", str(CRANK), "-o", str(out)]).exit_code == 0
    assert written_by_hybridtask(out)
    layout = json.loads(out.read_text())
    assert list(layout)[:2] == ["hybridtask", "version"]
    assert runner.invoke(app, ["layout", str(CRANK), "-o", str(out)]).exit_code == 0
    other = tmp_path / "notes.json"
    other.write_text('{"mine": 1}\n')
    result = runner.invoke(app, ["layout", str(CRANK), "-o", str(other)])
    assert result.exit_code == 2 and other.read_text() == '{"mine": 1}\n'
    assert runner.invoke(app, ["layout", str(CRANK), "-o", str(other), "--force"]).exit_code == 0
    assert written_by_hybridtask(other)
    result = runner.invoke(app, ["layout", str(CRANK), "-o", str(CRANK)])
    assert result.exit_code == 2


@pytest.mark.parametrize(("old", "new", "field"), [
    ("shape: cube", "shape: sphere", "environment.scene[1].shape"),
    ("size: [0.02, 0.12, 0.02]", "size: [0.02, -0.12, 0.02]", "environment.scene[1].size"),
    ('rotation: [{x: "s_D"}], size', 'rotation: [{x: "s_D_dot"}], size', "environment.scene[1]"),
])
def test_bad_scene_is_an_input_error_at_its_field(tmp_path: Path, old: str, new: str,
                                                   field: str) -> None:
    text = CRANK.read_text().replace("../../../tasks/robots/", f"{CRANK.parents[3]}/tasks/robots/")
    assert text.count(old) == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(old, new))
    result = CliRunner().invoke(app, ["validate", str(bad), "--json"])
    assert result.exit_code == 2, result.output
    error = json.loads(result.stdout)["error"]
    assert error["file"].endswith("bad.yaml") and error["line"] is not None
    assert (error["field"] or "").startswith(field), error


def _arrow_oracle(origin: np.ndarray, vector: np.ndarray, scale: float) -> np.ndarray:
    """An arrow's 9 numbers by hand: the half-way quaternion from x to the vector's
    direction (a half turn about z for −x, x for a zero vector), lengths |v| scale."""
    norm = float(np.linalg.norm(vector))
    d = vector / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
    q = (np.array([0.0, 0.0, 1.0, 0.0]) if d[0] <= -1.0 + 1e-12
         else np.array([0.0, -d[2], d[1], 1.0 + d[0]]))
    q = q / np.linalg.norm(q)
    return np.concatenate((origin, q, [(1.0 - HEAD) * norm * scale, HEAD * norm * scale]))


def test_scene_numbers_of_a_block() -> None:
    """The compiled /scene numbers: each arrow's pose turns x onto its vector (the oracle's
    quaternion, zero and −x vectors included) at C, and a shape's pose follows s."""
    from hybridtask.log.scene import scene_doubles, scene_geometry
    from hybridtask.model.system import build_system

    task = load_task(CRANK)
    env = build_system(task).environment
    geometry = scene_geometry(env)
    scale = task.environment.scene_scale
    rng = np.random.default_rng(3)
    n = 40
    s, contact = rng.standard_normal((n, env.e)), rng.standard_normal((n, 3))
    F, F_desired = rng.standard_normal((n, 6)), rng.standard_normal((n, 6))
    F[0], F[1, :3], F[2, 3:], F_desired[3, :3] = 0.0, [-2.0, 0.0, 0.0], [-1.0, 1e-9, 0.0], 0.0
    out = scene_doubles(geometry, scale, s, contact, F, F_desired)
    assert out.shape == (n, geometry.scene.width)
    for i in range(n):
        for k, (vector, factor) in enumerate(((F[i, :3], scale.force), (F[i, 3:], scale.torque),
                                              (F_desired[i, :3], scale.force))):
            np.testing.assert_allclose(out[i, 9 * k:9 * k + 9],
                                       _arrow_oracle(contact[i], vector, factor),
                                       rtol=0, atol=1e-15)
    # the shapes' poses are those of s alone, not of the wrenches
    again = scene_doubles(geometry, scale, s, contact[::-1], F[::-1], F_desired[::-1])
    np.testing.assert_array_equal(out[:, 27:], again[:, 27:])
    assert geometry.scene.shapes and not np.array_equal(out[0, 27:], out[1, 27:])
