"""Problem validation and JSON I/O (difftraj_ros.vehicle.problem)."""

import json
import math

import numpy as np
import pytest

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.vehicle.problem import JSON_REQUIRED, KeepOut, Problem


def core_dict(**changes):
    """The required JSON keys of the default problem, with changes."""
    d = {key: value for key, value in Problem().to_dict().items() if key in JSON_REQUIRED}
    d.update(changes)
    return d


def rejects(field, **kwargs):
    with pytest.raises(ConfigError) as info:
        Problem(**kwargs)
    assert info.value.field == field, str(info.value)
    assert isinstance(info.value, ValueError)
    return info.value


def test_defaults_validate_and_are_sensible():
    p = Problem()
    assert p.m_dry < p.m_wet and 0 < p.T_min <= p.T_max
    assert p.thrust_to_weight > 1
    assert isinstance(p.r0, tuple) and all(isinstance(v, float) for v in p.r0)
    np.testing.assert_array_equal(p.x0, [2, 2, 4, -0.5, -0.5, -1, 1, 0, 0, 0, 0, 0, 0, 3])
    assert p.cos_gimbal_max == pytest.approx(math.cos(math.radians(20)))
    assert p.tan_glideslope is None


def test_from_dict_of_core_keys_validates():
    assert Problem.from_dict(core_dict()) == Problem()


@pytest.mark.parametrize("field, kwargs", [
    ("r0", dict(r0=(0.0, float("nan"), 4.0))),
    ("v0", dict(v0=(0.0, 0.0, float("inf")))),
    ("v0", dict(v0=(0.0, 0.0, -float("inf")))),
    ("w0", dict(w0=(0.0, float("nan"), 0.0))),
    ("r0", dict(r0=(1.0, 2.0))),                       # wrong length
    ("r0", dict(r0="abc")),                            # not numbers
    ("T_min", dict(T_min=6.0, T_max=5.0)),
    ("T_min", dict(T_min=float("nan"))),
    ("T_max", dict(T_max=0.0)),
    ("m_dry", dict(m_dry=3.5, m_wet=3.0)),
    ("m_dry", dict(m_dry=3.0, m_wet=3.0)),             # equality is rejected too
    ("m_wet", dict(m_wet=-1.0)),
    ("q0", dict(q0=(1.0, 0.1, 0.0, 0.0))),
    ("q0", dict(q0=(0.5, 0.5, 0.5, 0.4))),
    ("q_f", dict(q_f=(2.0, 0.0, 0.0, 0.0))),
    ("gimbal_max_deg", dict(gimbal_max_deg=0.0)),
    ("gimbal_max_deg", dict(gimbal_max_deg=-5.0)),
    ("gimbal_max_deg", dict(gimbal_max_deg=90.5)),
    ("gimbal_max_deg", dict(gimbal_max_deg=120.0)),
    ("gimbal_max_deg", dict(gimbal_max_deg=True)),     # a bool is not a number
    ("glideslope_deg", dict(glideslope_deg=90.0)),
    ("glideslope_deg", dict(glideslope_deg=0.0)),
    ("objective", dict(objective="energy")),
    ("K", dict(K=2)),
    ("K", dict(K=20.0)),
    ("landing_box", dict(landing_box=(1.0, -1.0, -4.0, 4.0))),
    ("J", dict(J=(0.01, 0.0, 0.01))),
])
def test_bad_input_is_rejected_naming_the_field(field, kwargs):
    error = rejects(field, **kwargs)
    assert str(error).startswith(f"{field}:")


def test_bad_input_via_from_dict_names_the_field():
    with pytest.raises(ConfigError) as info:
        Problem.from_dict(core_dict(r0=[0.0, None, 1.0]))
    assert info.value.field == "r0"
    with pytest.raises(ConfigError) as info:
        Problem.from_dict(core_dict(T_min=9.0))
    assert info.value.field == "T_min"


def test_unit_quaternion_within_tolerance_is_accepted():
    q = np.array([1.0, 1e-4, 0.0, 0.0])
    q /= np.linalg.norm(q)
    assert Problem(q0=tuple(q)).q0 == pytest.approx(tuple(q))


def test_free_initial_attitude_is_accepted():
    p = Problem(q0=None)
    assert p.q0 is None
    np.testing.assert_array_equal(p.x0[6:10], [1.0, 0.0, 0.0, 0.0])
    assert Problem.from_dict(core_dict(q0=None)).q0 is None


def test_unknown_key_is_rejected():
    with pytest.raises(ConfigError) as info:
        Problem.from_dict(core_dict(thrust_max=5.0))
    assert info.value.field == "thrust_max"


@pytest.mark.parametrize("key", JSON_REQUIRED)
def test_missing_required_key_is_rejected(key):
    d = core_dict()
    del d[key]
    with pytest.raises(ConfigError) as info:
        Problem.from_dict(d)
    assert info.value.field == key
    assert "missing" in str(info.value)


def test_non_strict_from_dict_fills_defaults():
    assert Problem.from_dict({"T_max": 6.0}, strict=False) == Problem(T_max=6.0)


def test_to_dict_from_dict_round_trip():
    for p in (Problem(), Problem(q0=None, landing_site=None, glideslope_deg=20.0, objective="fuel", K=15),
              Problem(r0=(1.5, -0.25, 3.0), q0=(0.0, 1.0, 0.0, 0.0), T_min=0.7, T_max=0.7),
              Problem(keep_outs=(KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0)),
                                 KeepOut((-2.0, 1.0, 0.0), (1.0, 1.0, 1.0))))):
        d = p.to_dict()
        assert json.loads(json.dumps(d)) == d                 # plain JSON types
        assert Problem.from_dict(d) == p


def test_from_json_round_trip(tmp_path):
    p = Problem(r0=(1.0, -1.0, 3.5), gimbal_max_deg=35.0, landing_site=(0.5, -0.5))
    path = tmp_path / "p.json"
    path.write_text(json.dumps(p.to_dict(), indent=2))
    assert Problem.from_json(path) == p
    path.write_text(json.dumps(core_dict(T_max=4.0)))
    assert Problem.from_json(str(path)) == Problem(T_max=4.0)


def test_malformed_json_names_the_file_and_position(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{\n  "r0": [2.0, 2.0, 4.0],\n  "v0": [0.0, 0.0 -1.0]\n}\n')  # missing comma, line 3
    with pytest.raises(ConfigError) as info:
        Problem.from_json(path)
    assert info.value.field == str(path)
    message = str(info.value)
    assert "line 3" in message and "column" in message


def test_json_with_invalid_value_names_the_key(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(core_dict(m_dry=3.0)))
    with pytest.raises(ConfigError) as info:
        Problem.from_json(path)
    assert info.value.field == "m_dry"


def test_json_top_level_must_be_a_mapping(tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[1, 2, 3]")
    with pytest.raises(ConfigError) as info:
        Problem.from_json(path)
    assert info.value.field == str(path)


def test_missing_json_file_names_the_path(tmp_path):
    path = tmp_path / "absent.json"
    with pytest.raises(ConfigError) as info:
        Problem.from_json(path)
    assert info.value.field == str(path)


TOWER = {"center": [1.1, 0.9, 0.0], "semi_axes": [0.4, 0.4, 3.0]}


def test_keep_outs_in_json_become_volumes(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(core_dict(keep_outs=[TOWER])))
    problem = Problem.from_json(path)
    assert problem.keep_outs == (KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0)),)
    assert Problem().keep_outs == ()


@pytest.mark.parametrize("keep_outs, message", [
    ([{"center": [1.0, 1.0, 0.0], "semi_axes": [0.4, 0.0, 3.0]}], "semi-axes must be positive"),
    ([{"center": [1.0, 1.0, 0.0], "semi_axes": [0.4, -1.0, 3.0]}], "semi-axes must be positive"),
    ([{"center": [1.0, 1.0, float("nan")], "semi_axes": [0.4, 0.4, 3.0]}], "must be finite"),
    ([{"center": [1.0, 1.0], "semi_axes": [0.4, 0.4, 3.0]}], "expected 3 numbers"),
    ([{"center": [1.0, 1.0, 0.0]}], "semi_axes: missing required key"),
    ([{**TOWER, "radius": 1.0}], "radius: unknown key"),
    ([[1.0, 1.0, 0.0]], "expected a mapping"),
    ([TOWER, {"center": [2.0, 2.0, 4.5], "semi_axes": [1.0, 1.0, 1.0]}], "start position"),
    ([{"center": [0.2, 0.0, 0.0], "semi_axes": [0.5, 0.5, 0.5]}], "landing site"),
])
def test_bad_keep_outs_are_rejected_naming_the_volume(keep_outs, message):
    error = rejects("keep_outs[1]" if len(keep_outs) == 2 else "keep_outs[0]", keep_outs=keep_outs)
    assert message in str(error), str(error)


def test_keep_outs_must_be_a_list():
    rejects("keep_outs", keep_outs=TOWER)
    rejects("keep_outs", keep_outs=3)


def test_a_free_site_may_lie_in_a_box_that_overlaps_a_volume():
    problem = Problem(landing_site=None, keep_outs=({"center": [0.0, 0.0, 0.0], "semi_axes": [0.5, 0.5, 0.5]},))
    assert len(problem.keep_outs) == 1


def test_keep_outs_load_from_a_list_or_a_problem_file(tmp_path):
    from difftraj_ros.vehicle.problem import load_keep_outs
    listed, problem_file = tmp_path / "list.json", tmp_path / "problem.json"
    listed.write_text(json.dumps([TOWER]))
    problem_file.write_text(json.dumps(core_dict(keep_outs=[TOWER])))
    assert load_keep_outs(listed) == load_keep_outs(problem_file) == (KeepOut(**TOWER),)
    listed.write_text(json.dumps([TOWER, {"center": [0, 0, 0]}]))
    with pytest.raises(ConfigError, match=r"list.json: keep_outs\[1\]: semi_axes: missing required key"):
        load_keep_outs(listed)
    listed.write_text(json.dumps("a tower"))
    with pytest.raises(ConfigError, match="expected a list"):
        load_keep_outs(listed)
