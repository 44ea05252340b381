"""Scenario loading: defaults, override order and error messages naming the offending key."""

import dataclasses as dc
import math

import numpy as np
import pytest

from drake_mm.config import RANGES, Scenario, ScenarioError, load_scenario


def test_defaults_load():
    s = load_scenario()
    assert s == Scenario()
    # Paper, Section VI-A: base 0.1 m/s and 0.25 rad/s; arm 0.5 rad/s and 0.25 rad/s^2.
    assert (s.base.v_max, s.base.omega_max) == (0.1, 0.25)
    assert (s.arm.velocity_max, s.arm.acceleration_max) == (0.5, 0.25)
    assert [g.name for g in s.grasps] == ["side_minus_x", "side_plus_x", "top"]
    for g in s.grasps:
        assert math.isclose(math.hypot(*g.approach), 1.0)
        assert math.isclose(math.hypot(*g.closing), 1.0)
        assert abs(sum(a * c for a, c in zip(g.approach, g.closing))) < 1e-12
    assert len(s.arm.tucked) == 6
    # Each call gets fresh mutable defaults (no shared lists between instances).
    s.arm.tucked[0] = 99.0
    assert Scenario().arm.tucked[0] != 99.0


def test_plain_file(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("base:\n  v_max: 0.3\n  omega_max: 0.4\ncontrol: {horizon: 7}\n")
    s = load_scenario(f)
    assert (s.base.v_max, s.base.omega_max, s.control.horizon) == (0.3, 0.4, 7)
    # Untouched fields keep their defaults.
    assert s.control.dt == Scenario().control.dt
    assert s.arm == Scenario().arm
    # str paths work as well as Path.
    assert load_scenario(str(f)) == s


def test_override_order_file_child_text(tmp_path):
    f = tmp_path / "multi.yaml"
    f.write_text(
        "fast:\n"
        "  base: {v_max: 0.5, omega_max: 0.6}\n"
        "  control: {dt: 1.0, horizon: 10}\n"
        "slow:\n"
        "  base: {v_max: 0.05}\n"
        "  control: {dt: 3.0}\n"
        "  noise: {position_per_m: 0.0}\n"
    )
    slow = load_scenario(f, "slow")
    assert slow.base.v_max == 0.05
    assert slow.base.omega_max == 0.25  # default, the "fast" child is not applied
    assert slow.control.dt == 3.0
    assert slow.control.horizon == 25  # default
    assert slow.noise.position_per_m == 0.0
    fast = load_scenario(f, "fast")
    assert (fast.base.v_max, fast.base.omega_max, fast.control.horizon) == (0.5, 0.6, 10)

    # Text is applied last, on top of the child, field by field inside nested structs.
    s = load_scenario(f, "fast", "control: {dt: 2.0}\nbase: {omega_max: 0.7}")
    assert s.control.dt == 2.0  # text beats child
    assert s.control.horizon == 10  # child survives a partial text override
    assert s.base.v_max == 0.5  # child
    assert s.base.omega_max == 0.7  # text
    assert s.noise == Scenario().noise  # default


def test_text_only_and_list_replacement():
    s = load_scenario(scenario_text="grasps:\n- {name: only, p_OG: [0, 0, 0.1]}\n")
    assert [g.name for g in s.grasps] == ["only"]
    g = s.grasps[0]
    assert g.p_OG == [0.0, 0.0, 0.1]
    default = Scenario().grasps[0].__class__()
    assert g.approach == default.approach and g.closing == default.closing
    s = load_scenario(scenario_text="arm: {tucked: [0, -1.5, 1, -1, -1.5, 0]}")
    assert s.arm.tucked == [0.0, -1.5, 1.0, -1.0, -1.5, 0.0]
    assert s.arm.velocity_max == Scenario().arm.velocity_max


def _raises_naming(key, **kwargs):
    with pytest.raises(ScenarioError) as info:
        load_scenario(**kwargs)
    assert key in str(info.value), f"{key!r} not named in: {info.value}"
    return str(info.value)


@pytest.mark.parametrize(
    "text,key",
    [
        ("bogus_key: 1", "bogus_key"),
        ("base: {v_maxx: 0.2}", "v_maxx"),
        ("grasps: [{name: a, foo: 1}]", "foo"),
        ("control: {dtt: 1.0}", "dtt"),
    ],
)
def test_unknown_key(text, key):
    _raises_naming(key, scenario_text=text)


def test_unknown_key_in_file_and_child(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("base: {v_max: 0.2}\nwhatever: 3\n")
    _raises_naming("whatever", scenario_file=f)
    f.write_text("good:\n  base: {v_max: 0.2}\nbad:\n  base: {speed: 0.2}\n")
    assert load_scenario(f, "good").base.v_max == 0.2
    _raises_naming("speed", scenario_file=f, scenario_name="bad")


@pytest.mark.parametrize(
    "text,key",
    [
        ("control: {horizon: 2.5}", "horizon"),
        ("base: {v_max: true}", "v_max"),
        ("sampler: {random_heading: 0.5}", "random_heading"),
        ("directives: 5", "directives"),
        ("base: {v_max: fast}", "v_max"),
        ("arm: {tucked: 3.0}", "tucked"),
    ],
)
def test_wrong_type(text, key):
    _raises_naming(key, scenario_text=text)


@pytest.mark.parametrize(
    "text,key",
    [
        ("base: {v_max: -1.0}", "v_max"),
        ("base: {omega_max: 0.0}", "omega_max"),
        ("arm: {velocity_max: 0}", "velocity_max"),
        ("arm: {acceleration_max: -0.1}", "acceleration_max"),
        ("arm: {tucked: [1, 2]}", "tucked"),
        ("control: {dt: 0}", "dt"),
        ("control: {horizon: 0}", "horizon"),
        ("control: {collision_substeps: 0}", "collision_substeps"),
        ("noise: {position_per_m: -0.1}", "position_per_m"),
        ("noise: {yaw_per_m: -1}", "yaw_per_m"),
        ("sampler: {start_distance: [3.0, 2.0]}", "start_distance"),
        ("sampler: {start_distance: [0.0, 2.0]}", "start_distance"),
        ("sampler: {start_distance: [1.0]}", "start_distance"),
        ("sampler: {object_yaw: [1.0, 0.0]}", "object_yaw"),
        ("grasps: []", "grasps"),
        ("grasps: [{name: a}, {name: a}]", "duplicate grasp names"),
        ("grasps: [{name: a, approach: [1, 0, 0], closing: [1, 0, 0]}]", "approach"),
        ("grasps: [{name: a, p_OG: [.nan, 0, 0]}]", "p_OG"),
        ("grasps: [{name: a, closing: [0, 1]}]", "closing"),
    ],
)
def test_bad_value(text, key):
    _raises_naming(key, scenario_text=text)


def test_missing_file(tmp_path):
    missing = tmp_path / "nope.yaml"
    _raises_naming("nope.yaml", scenario_file=missing)


def test_missing_child(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text("a:\n  base: {v_max: 0.2}\n")
    _raises_naming("not_there", scenario_file=f, scenario_name="not_there")


def test_name_without_file_reads_the_packaged_variants():
    _raises_naming("authors-limits", scenario_name="x")  # the message lists the known names
    assert load_scenario(scenario_name="default") == Scenario()


def test_per_joint_limits_scalar_or_six():
    s = load_scenario(scenario_text="arm: {velocity_max: 1, acceleration_max: [1, 2, 3, 4, 5, 6]}")
    np.testing.assert_array_equal(s.arm.velocity_limits(), np.ones(6))
    np.testing.assert_array_equal(s.arm.acceleration_limits(), [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(Scenario().arm.velocity_limits(), np.full(6, 0.5))
    for bad in ("[1, 2]", "[1, 1, 1, 1, 1, -1]", "[1, 1, 1, 1, 1, .nan]"):
        _raises_naming("velocity_max", scenario_text=f"arm: {{velocity_max: {bad}}}")


def test_authors_limits_double_the_wrists_only():
    s = load_scenario(scenario_name="authors-limits")
    np.testing.assert_array_equal(s.arm.velocity_limits(), [0.5, 0.5, 0.5, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(s.arm.acceleration_limits(), [0.25] * 3 + [0.5] * 3)
    assert dc.replace(s, arm=Scenario().arm) == Scenario()  # nothing else differs


def test_malformed_yaml():
    with pytest.raises(ScenarioError):
        load_scenario(scenario_text="base: {v_max: [")


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)
    assert dc.is_dataclass(Scenario)


def test_shipped_default_yaml_spells_out_the_defaults():
    from importlib import resources

    path = resources.files("drake_mm.scenarios") / "default.yaml"
    assert load_scenario(str(path), "default") == Scenario()
    gt = load_scenario(str(path), "ground_truth")
    assert gt.noise.position_per_m == 0.0 and gt.noise.yaw_per_m == 0.0


def _scalar_keys(obj=None, path=()):
    """Dotted keys of every number (or list of numbers) of the scenario, grasps aside."""
    obj = Scenario() if obj is None else obj
    for f in dc.fields(obj):
        v = getattr(obj, f.name)
        if dc.is_dataclass(v):
            yield from _scalar_keys(v, (*path, f.name))
        elif isinstance(v, bool) or isinstance(v, str):
            continue
        elif isinstance(v, int | float) or (
            isinstance(v, list) and v and not isinstance(v[0], str) and not dc.is_dataclass(v[0])
        ):
            yield ".".join((*path, f.name))


def test_every_numeric_key_has_a_range_and_the_defaults_lie_inside():
    assert set(RANGES) == set(_scalar_keys())
    for name in ("default", "ground_truth", "authors-limits"):
        load_scenario(scenario_name=name)  # every packaged variant inside its ranges


def _yaml(key: str, value) -> str:
    block, name = key.split(".")
    default = getattr(getattr(Scenario(), block), name)
    if isinstance(default, list):
        value = [value] * len(default)
    elif isinstance(default, int):
        value = int(value)
    return f"{block}: {{{name}: {value}}}"


@pytest.mark.parametrize("key", sorted(RANGES))
def test_a_value_outside_a_range_names_the_key_and_the_range(key):
    allowed = RANGES[key]
    span = allowed.high - allowed.low
    for value in (allowed.high + max(1.0, span), allowed.low - max(1.0, span)):
        msg = _raises_naming(key, scenario_text=_yaml(key, value))
        assert f"must be in {allowed}" in msg and "\n" not in msg, msg
    for value in (allowed.low, allowed.high):  # closed ends are allowed
        if not (allowed.open_low if value == allowed.low else allowed.open_high):
            try:
                load_scenario(scenario_text=_yaml(key, value))
            except ScenarioError as e:  # only a relation between keys may refuse it
                assert key not in str(e) or "must be in" not in str(e), str(e)


@pytest.mark.parametrize(
    "text, key, allowed",
    [
        # The hangs and allocation: each was accepted and made one episode run for
        # minutes (or asked for 7 TiB); now each is refused at load, naming its range.
        ("control: {collision_substeps: 1000000000000}", "control.collision_substeps", "[1, 50]"),
        ("planners: {pbp_count: 1000000000000}", "planners.pbp_count", "[1, 360]"),
        ("sampler: {start_distance: [1e12, 1e12]}", "sampler.start_distance", "(0, 20]"),
        ("control: {horizon: 1000000000000}", "control.horizon", "[1, 200]"),
        ("control: {dt: 1e-6}", "control.dt", "[0.1, 10]"),
        ("noise: {position_per_m: 1e12}", "noise.position_per_m", "[0, 0.1]"),
        ("irm: {workers: 10000}", "irm.workers", "[1, 16]"),
    ],
)
def test_the_values_that_hung_an_episode_are_refused_with_their_range(text, key, allowed):
    msg = _raises_naming(key, scenario_text=text)
    assert f"{key} must be in {allowed}" in msg, msg


@pytest.mark.parametrize("text", ["2e-100", "abcdef", "a", "1e12"])
def test_a_text_for_the_joint_limits_is_an_error_not_a_crash(text):
    # The typed loader splits a text into characters for a list[float] | float field; six of
    # them used to reach the checks as strings (a TypeError and a traceback).
    msg = _raises_naming("arm.velocity_max", scenario_text=f"arm: {{velocity_max: {text}}}")
    assert "[0.01, 10]" in msg and repr(text) in msg, msg
