"""``difftraj config`` (difftraj_ros.cli.config): config/planner.yaml and the docs table are the generated text."""

import yaml

from difftraj_ros.cli import config, main
from difftraj_ros.ros.parameters import default_parameters, flatten


def test_the_parameter_file_and_the_docs_table_are_the_generated_text(capsys):
    assert main(["config", "--check"]) == 0, capsys.readouterr().err


def test_a_drifted_comment_fails_the_check_and_write_restores_it(tmp_path, monkeypatch, capsys):
    copy, docs = tmp_path / "planner.yaml", tmp_path / "planner_node.md"
    copy.write_text(config.PARAMETER_FILE.read_text().replace("# largest width of a target's", "# widest", 1))
    docs.write_text(config.DOCS.read_text())
    monkeypatch.setattr(config, "PARAMETER_FILE", copy)
    monkeypatch.setattr(config, "DOCS", docs)
    monkeypatch.setattr(config, "ROOT", tmp_path)
    assert main(["config", "--check"]) == 1 and "planner.yaml differs" in capsys.readouterr().err
    assert main(["config", "--write"]) == 0 and main(["config", "--check"]) == 0
    assert copy.read_text() == config.planner_yaml()


def test_the_generated_file_holds_every_parameter_with_its_default_and_a_comment():
    text = config.planner_yaml()
    assert flatten(yaml.safe_load(text)["planner"]["ros__parameters"]) == default_parameters()
    entries = [line for line in text.splitlines() if ": " in line and not line.lstrip().startswith("#")]
    assert len(entries) == len(default_parameters()) and all("  # " in line or " # " in line for line in entries)
    assert all(len(line) <= config.WIDTH for line in text.splitlines())
