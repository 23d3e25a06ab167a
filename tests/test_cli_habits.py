"""The CLI follows its users' habits: -h, completion, metavars, schema, bound symbols."""

from __future__ import annotations

import json
from pathlib import Path

from helpers import cli_invoke

ROOT = Path(__file__).resolve().parent.parent


def test_short_help_everywhere() -> None:
    for args in ((), ("compile",), ("simulate",), ("validate",), ("export",), ("schema",)):
        result = cli_invoke(*args, "-h")
        assert result.exit_code == 0, (args, result.output)
        assert "Usage:" in result.output


def test_completion_options_are_offered() -> None:
    result = cli_invoke("--help")
    assert "--install-completion" in result.output and "--show-completion" in result.output


def test_metavars_say_what_goes_there() -> None:
    text = cli_invoke("simulate", "-h").output
    for metavar in ("FILE", "--torques LOG.mcap", "--set NAME=VALUE", "--scale NAME=FACTOR",
                    "--duration SECONDS", "--substeps N", "-o, --output DIR"):
        assert metavar in text, metavar
    text = cli_invoke("compile", "-h").output
    assert "--rate HZ" in text and "--max-steps N" in text and "<bool>" not in text


def test_schema_prints_the_schema_and_its_path() -> None:
    path = cli_invoke("schema", "--path")
    assert path.exit_code == 0
    installed = Path(path.stdout.strip())
    assert installed.is_file()
    printed = cli_invoke("schema")
    assert json.loads(printed.stdout) == json.loads(installed.read_text(encoding="utf-8"))
    assert json.loads(printed.stdout) == json.loads(
        (ROOT / "schemas" / "task.schema.json").read_text(encoding="utf-8"))


def test_bounds_read_the_same_in_json_as_in_tables() -> None:
    task = ROOT / "tests" / "data" / "compile_cli" / "crank_short.yaml"
    result = cli_invoke("validate", "--json", "--path-rate", "50", task)
    bounds = {c["bound"] for c in json.loads(result.stdout)["checks"]}
    assert bounds == {"≤", "≥"}
    table = cli_invoke("validate", "--path-rate", "50", task).stdout
    assert "≤" in table and "≥" in table


def test_the_progress_bar_names_each_phase() -> None:
    """Before the first sample the bar says what runs (the model's build, then code
    generation and gcc when the kernels are not cached), then counts the samples."""
    from hybridtask.cli import _Progress

    progress = _Progress("building the model", enabled=False, samples="compiling samples")
    shown = progress._bar.tasks[0]
    assert shown.description == "building the model" and shown.total is None
    for phase in ("generating code", "compiling with gcc"):
        progress.phase(phase)
        assert shown.description == phase
    progress(64, 4001)
    assert shown.description == "compiling samples" and shown.total == 4001
    assert shown.fields["count"] == "64/4001 samples"
    progress.phase("compiling with gcc")  # a late phase does not relabel the samples
    assert shown.description == "compiling samples"
