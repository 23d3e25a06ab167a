"""The README's examples do what the README says (through the CLI, as a user types them)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import cli_invoke

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
CRANK = str(ROOT / "tasks" / "crank_free_knob.yaml")
PERTURBED = ("--scale", "I_c=1.2", "--scale", "m_c=1.2")


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    """The showcase, both controllers, as summaries."""
    out = {}
    for controller in ("feedforward", "hybrid"):
        folder = tmp_path_factory.mktemp(controller)
        result = cli_invoke("simulate", CRANK, "--controller", controller, *PERTURBED,
                            "--json", "-o", str(folder / "report"))
        out[controller] = {"code": result.exit_code, **json.loads(result.stdout)}
    return out


def _check(summary: dict, name: str) -> dict:
    return next(c for c in summary["checks"] if c["name"] == name)


def test_the_readme_shows_the_perturbed_plant_example() -> None:
    assert ("hybridtask simulate tasks/crank_free_knob.yaml --controller hybrid "
            "--scale I_c=1.2 --scale m_c=1.2") in README


def test_on_the_perturbed_plant_hybrid_tracks_and_feedforward_does_not(perturbed) -> None:
    hybrid, feedforward = perturbed["hybrid"], perturbed["feedforward"]
    assert hybrid["code"] == 0, [c for c in hybrid["checks"] if not c["passed"]]
    assert feedforward["code"] == 1
    tracked = _check(hybrid, "sim_s_tracking_rad")
    drifted = _check(feedforward, "sim_s_tracking_rad")
    assert tracked["passed"] and tracked["value"] < 1e-3
    assert not drifted["passed"] and drifted["value"] > 1.0  # the crank misses the top
    assert drifted["value"] > 1000 * tracked["value"]
