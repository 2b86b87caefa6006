"""Flat ROS parameters of the planner node (difftraj_ros.ros.parameters) and config/planner.yaml."""

import dataclasses
from pathlib import Path

import pytest

from difftraj_ros.composition.composed import CompositionConfig
from difftraj_ros.core.validation import ENTRIES, SPEC, ConfigError
from difftraj_ros.planning.config import REFINEMENT_SCVX, PlannerConfig
from difftraj_ros.ros.arguments import check_arguments
from difftraj_ros.ros.parameter_handler import describe
from difftraj_ros.ros.parameters import (
    NodeSettings,
    declarations,
    default_parameters,
    flatten_planner,
    from_parameters,
    load_parameter_file,
    parameter_help,
    parameter_table,
)
from difftraj_ros.scvx.solver import ScvxSettings

PARAMETER_FILE = Path(__file__).resolve().parents[2] / "config" / "planner.yaml"


def test_the_parameter_file_holds_exactly_the_built_in_defaults():
    assert load_parameter_file(PARAMETER_FILE) == default_parameters()


def test_parameters_round_trip_through_the_config():
    node, config = from_parameters(default_parameters())
    assert node == NodeSettings()
    assert {**dataclasses.asdict(node), **flatten_planner(config)} == default_parameters()
    assert config.glideslope_deg == 30.0 and config.scvx == ScvxSettings(**REFINEMENT_SCVX)
    assert config.composition.risk.nodes == (-5, -4, -3, -2, -1)


def test_zero_glideslope_turns_it_off():
    _, config = from_parameters({"glideslope_deg": 0.0})
    assert config.glideslope_deg is None


@pytest.mark.parametrize("changes, name", [
    ({"candidates": 0}, "candidates"),
    ({"sampler": "euler"}, "sampler"),
    ({"replan_rate_hz": -1.0}, "replan_rate_hz"),
    ({"deadline_s": float("nan")}, "deadline_s"),
    ({"vehicle.T_min": 9.0}, "T_min"),
    ({"composition.risk.weights": [1.0]}, "risk.weights"),
    ({"scvx.backend": "ecos"}, "backend"),
    ({"frame_id": ""}, "frame_id"),
    ({"no_such_parameter": 1}, "no_such_parameter"),
])
def test_bad_parameters_are_rejected_by_name(changes, name):
    with pytest.raises(ConfigError, match=name):
        from_parameters(changes)


def test_a_parameter_file_without_the_node_section_is_rejected(tmp_path):
    path = tmp_path / "other.yaml"
    path.write_text("other_node:\n  ros__parameters: {candidates: 8}\n")
    with pytest.raises(ConfigError, match="no section for node /planner"):
        load_parameter_file(path)
    path.write_text("/**:\n  ros__parameters:\n    scvx: {max_iterations: 5}\n")
    assert load_parameter_file(path) == {"scvx.max_iterations": 5}


# --- the command line check (difftraj_ros.ros.arguments.check_arguments) -------------------------

def check(tmp_path, text, *extra):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    check_arguments(["--ros-args", "--params-file", str(path), *extra], "planner", default_parameters())


@pytest.mark.parametrize("text, extra, match", [
    ("planner:\n  ros__parameters: {candidtes: 8}\n", (), "unknown parameter 'candidtes'.*did you mean 'candidates'"),
    ("other_node:\n  ros__parameters: {candidates: 8}\n", (), "no section for node /planner"),
    ("planner:\n  ros__parameters: {candidates: 8\n", (), "cannot read parameter file"),
    ("planner: [1, 2]\n", (), "section 'planner'"),
    ("- just a list\n", (), "not a ROS parameter file"),
    ("/ns/planner:\n  ros__parameters: {candidates: 8}\n", (), "no section for node /planner"),
    ("planner:\n  ros__parameters: {candidates: 8}\n", ("-p", "deadine_s:=1.0"), "deadine_s.*did you mean"),
    ("/**:\n  ros__parameters: {candidtes: 8}\n", (), "'candidtes' is not a parameter.*did you mean 'candidates'"),
    ("/**/planner:\n  ros__parameters: {scvx: {max_iteratons: 5}}\n", (), "did you mean 'scvx.max_iterations'"),
    ("planner:\n  ros__parameters: {candidates: 8}\n", ("-p", "mcap_dir:="), "mcap_dir.*has no value"),
])
def test_bad_parameter_files_and_names_are_refused_in_one_line(tmp_path, text, extra, match):
    with pytest.raises(ConfigError, match=match) as info:
        check(tmp_path, text, *extra)
    assert "\n" not in str(info.value)


def test_valid_parameter_files_pass(tmp_path):
    check(tmp_path, "planner:\n  ros__parameters: {candidates: 8, use_sim_time: true, scvx: {max_iterations: 5}}\n")
    check(tmp_path, "/**:\n  ros__parameters: {anything_for_other_nodes: 1, rate_hz: 2.0}\n")   # other nodes' names
    check(tmp_path, "/ns/planner:\n  ros__parameters: {candidates: 8}\n", "-r", "__ns:=/ns")
    check(tmp_path, "lander:\n  ros__parameters: {candidates: 8}\n", "-r", "__node:=lander")
    check(tmp_path, "/**/planner:\n  ros__parameters: {candidates: 8}\nother:\n  ros__parameters: {x: 1}\n",
          "-r", "__ns:=/a/b", "-p", "other:x:=2")
    check_arguments([str(PARAMETER_FILE)], "planner", default_parameters())   # not a ROS argument: ignored
    with pytest.raises(ConfigError, match="missing.yaml"):
        check_arguments(["--ros-args", "--params-file", str(tmp_path / "missing.yaml")], "planner",
                        default_parameters())


# --- parameter metadata: one source for descriptors, --help and the documentation ------------------

DOCS = Path(__file__).resolve().parents[2] / "docs" / "planner_node.md"


# Ends that are refused only together with another setting's default (the checks of the pair).
COUPLED = {"vehicle.m_dry": "below wet mass", "vehicle.T_min": "exceeds maximum thrust",
           "vehicle.T_max": "exceeds maximum thrust", "scvx.t_f_min": "t_f_min < t_f_max",
           "scvx.t_f_max": "t_f_min < t_f_max"}
FREE_TEXT = ("model_path", "mcap_dir", "frame_id")   # strings without a list of choices


def test_every_setting_is_declared_with_a_description_and_numbers_with_a_range():
    sections = (NodeSettings, PlannerConfig, ScvxSettings, CompositionConfig, *map(type, (
        CompositionConfig().glideslope, CompositionConfig().risk, CompositionConfig().mcmc)))
    for cls in sections:   # a field added without parameter() (or a section) fails here
        for f in dataclasses.fields(cls):
            default = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
            assert SPEC in f.metadata or ENTRIES in f.metadata or dataclasses.is_dataclass(default), f.name
    for name, (spec, default) in declarations().items():
        assert spec.description, name
        if isinstance(default, bool):
            continue
        if isinstance(default, str):
            assert spec.choices or name in FREE_TEXT, f"{name}: a string setting needs its choices"
            assert not spec.choices or default in spec.choices, name
        else:
            assert spec.range is not None, f"{name}: a number needs a range"


def test_the_ends_of_every_range_are_valid_and_beyond_them_refused():
    for name, (spec, default) in declarations().items():
        if spec.range is None:
            continue
        kind = type(default[0]) if isinstance(default, list) else type(default)
        for value, outside in ((spec.low, spec.low - 1), (spec.high, spec.high + 1)):
            as_set = (lambda v: [kind(v)] * len(default)) if isinstance(default, list) else kind
            try:
                from_parameters({name: as_set(value)})
            except ConfigError as exc:
                assert name in COUPLED and COUPLED[name] in str(exc), (name, value, exc)
            with pytest.raises(ConfigError, match=name.rsplit(".", 1)[-1]):
                from_parameters({name: as_set(outside)})


def test_the_descriptors_advertise_the_declarations():
    for name, (spec, default) in declarations().items():
        descriptor = describe(name)
        assert descriptor.description == spec.text
        bounds = descriptor.integer_range or descriptor.floating_point_range
        scalar = isinstance(default, (int, float)) and not isinstance(default, bool)
        assert (None if not bounds else (bounds[0].from_value, bounds[0].to_value)) == (spec.range if scalar else None)


def test_the_documentation_table_and_help_are_generated_from_the_declarations():
    start, end = "<!-- parameters -->\n", "\n<!-- /parameters -->"
    text = DOCS.read_text()
    table = text[text.index(start) + len(start):text.index(end)]
    assert table == parameter_table(), "docs/planner_node.md: paste parameter_table() between the markers"
    help_text = parameter_help()
    assert all(f"  {name} = " in help_text for name in default_parameters())
