"""Scenario-value fuzzing: every numeric key of the scenario, set to a non-finite, negative,
zero or huge value, gives a one-line error naming the key and its allowed range (exit 2), or a
valid run of ``evaluate --episodes 1`` -- the command that uses every key (every registered
method, the lower bound, the IRM) -- that ends within seconds.

``ik`` reads only a few keys: fuzzed through it, ``control: {collision_substeps: 1e12}`` and
``sampler: {start_distance: [1e12, 1e12]}`` counted as valid while one episode of ``evaluate``
ran for minutes. The default suite runs the accepted values grouped (all zeros in one
scenario, all negatives in another) and the loop-count keys at their upper bounds; the slow
suite (``-m slow``) runs every accepted value and both ends of every range one by one.
"""

import dataclasses as dc
import signal
import time

import pytest
import yaml

from drake_mm.cli import main
from drake_mm.config import RANGES, Scenario, ScenarioError, load_scenario

BAD = {
    "nan": ".nan",
    "inf": ".inf",
    "-inf": "-.inf",
    "negative": "-1",
    "zero": "0",
    "huge": "1e12",
    "huge-int": "1000000000000",  # an integer key reads 1e12 as a float and refuses it
}

#: Seconds one ``evaluate --episodes 1`` (ten methods and the bound, ~2-5 s on two shared
#: cores at any bound) may take here before it counts as the hang it guards against.
EPISODE_SECONDS = 30.0


def _numeric_keys(obj=None, path=()):
    """Dotted paths of every int/float field (lists of numbers included, not grasps)."""
    obj = Scenario() if obj is None else obj
    for f in dc.fields(obj):
        v = getattr(obj, f.name)
        if dc.is_dataclass(v):
            yield from _numeric_keys(v, (*path, f.name))
        elif isinstance(v, bool):
            continue
        elif isinstance(v, int | float):
            yield (*path, f.name), v
        elif isinstance(v, list) and v and all(isinstance(x, int | float) for x in v):
            yield (*path, f.name), v


KEYS = list(_numeric_keys())


def _value(default, text: str) -> str:
    return "[" + ", ".join([text] * len(default)) + "]" if isinstance(default, list) else text


def _yaml(path, text):
    if len(path) == 1:
        return f"{path[0]}: {text}"
    return f"{path[0]}: {{{path[1]}: {text}}}"


def _cases(path, default):
    """(label, value text) of the BAD values that the key's type admits."""
    for label, text in BAD.items():
        if isinstance(default, int) and label in ("nan", "inf", "-inf"):
            continue  # not an integer: the typed loader rejects it (test_config)
        yield label, _value(default, text)


def test_the_fuzzed_keys_cover_the_scenario():
    names = {".".join(p) for p, _ in KEYS}
    assert {
        "base.v_max",
        "arm.tucked",
        "control.dt",
        "control.collision_substeps",
        "planners.pbp_count",
        "sampler.start_distance",
        "rewards.alpha1",
        "irm.position_step",
    } <= names
    assert len(KEYS) >= 45  # every numeric key of the 12 blocks
    assert names == set(RANGES)  # and each has a range


@pytest.mark.parametrize("path, default", KEYS, ids=[".".join(p) for p, _ in KEYS])
def test_every_numeric_key_is_refused_naming_its_range_or_accepted_inside_it(path, default):
    key = ".".join(path)
    for label, value in _cases(path, default):
        try:
            sc = load_scenario(scenario_text=_yaml(path, value))
        except ScenarioError as e:
            msg = str(e)
            assert "\n" not in msg and key in msg, msg
            if label not in ("nan", "inf", "-inf"):  # a finite value: out of its range
                assert str(RANGES[key]) in msg or "[min, max]" in msg, msg
            continue
        got = getattr(getattr(sc, path[0]), path[1])
        assert all(v in RANGES[key] for v in (got if isinstance(got, list) else [got])), key


def _accepted(label: str) -> dict:
    """Every key's BAD[label] value that loads, as one nested scenario dict."""
    tree: dict = {}
    for path, default in KEYS:
        text = _value(default, BAD[label])
        try:
            load_scenario(scenario_text=_yaml(path, text))
        except ScenarioError:
            continue
        tree.setdefault(path[0], {})[path[1]] = yaml.safe_load(text)
    return tree


class _Hung(BaseException):  # not an Exception: nothing on the way can swallow it
    pass


def _evaluate(capsys, tmp_path, text: str, *extra: str) -> float:
    """Runs ``evaluate --episodes 1`` on the scenario text in this process; asserts exit 0, or
    exit 2 with a one-line error (a refusal of the command itself, e.g. a start pose in the
    table); returns the seconds it took."""

    def hung(signum, frame):
        raise _Hung(f"evaluate --episodes 1 ran past {4 * EPISODE_SECONDS:.0f} s: {text}")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(int(4 * EPISODE_SECONDS))
    t0 = time.perf_counter()
    try:
        argv = ["evaluate", "--episodes", "1", "--quiet", "--out", str(tmp_path / "ev")]
        rc = main([*argv, "--scenario-text", text, *extra])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    seconds = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert rc == 0 or (rc == 2 and "\n" not in err), (text, rc, err)
    return seconds


@pytest.mark.parametrize("label", ["zero", "negative"])
def test_the_accepted_values_together_run_one_episode_of_every_method(label, irm, capsys, tmp_path):
    tree = _accepted(label)
    assert len(tree) >= 3, tree  # zeros and negatives are accepted in several blocks
    for label_huge in ("huge", "huge-int", "nan", "inf", "-inf"):
        assert _accepted(label_huge) == {}, label_huge  # past every upper bound: all refused
    text = yaml.safe_dump(tree, default_flow_style=True, width=10_000).strip()
    assert _evaluate(capsys, tmp_path, text) < EPISODE_SECONDS, text


def _at_bound(key: str, end: str) -> str:
    block, name = key.split(".")
    allowed, default = RANGES[key], getattr(getattr(Scenario(), block), name)
    v = allowed.high if end == "high" else allowed.low
    if end == "high" and allowed.open_high:
        v = v * (1 - 1e-9)
    if end == "low" and allowed.open_low:
        v = v + 1e-9 * max(1.0, allowed.high)
    text = repr(int(v)) if isinstance(default, int) else repr(float(v))
    return _yaml((block, name), _value(default, text))


#: The keys that set a loop count or an allocation of an episode, at the end that costs most
#: (the first three are the issue's findings: minutes of one episode, or a 7 TiB array).
COST = [
    ("control.collision_substeps", "high"),
    ("planners.pbp_count", "high"),
    ("sampler.start_distance", "high"),
]
COST_SLOW = [
    ("control.horizon", "high"),
    ("planners.max_steps", "high"),
    ("planners.max_replans", "high"),
    ("planners.mnmm_seeds", "high"),
    ("navigation.nlp_intervals", "high"),
    ("noise.position_per_m", "high"),
    ("control.dt", "low"),
    ("base.v_max", "low"),
    ("arm.velocity_max", "low"),
]


@pytest.mark.parametrize("key, end", COST, ids=[k for k, _ in COST])
def test_a_loop_count_key_at_its_upper_bound_keeps_an_episode_short(
    key, end, irm, capsys, tmp_path
):
    text = _at_bound(key, end)
    assert _evaluate(capsys, tmp_path, text) < EPISODE_SECONDS, text


def test_the_largest_noise_keeps_an_episode_short(irm, capsys, tmp_path):
    # The scenario's largest noise factor times the CLI's largest scale: the estimate is
    # anywhere within ten times the distance (this once grew memory without bound).
    text = "noise: {position_per_m: 0.1, yaw_per_m: 0.1}"
    assert _evaluate(capsys, tmp_path, text, "--noise", "100") < EPISODE_SECONDS


@pytest.mark.slow
@pytest.mark.parametrize("key, end", COST_SLOW, ids=[k for k, _ in COST_SLOW])
def test_every_loop_count_key_at_its_costly_end_keeps_an_episode_short(
    key, end, irm, capsys, tmp_path
):
    text = _at_bound(key, end)
    assert _evaluate(capsys, tmp_path, text) < EPISODE_SECONDS, text


@pytest.mark.slow
@pytest.mark.parametrize("path, default", KEYS, ids=[".".join(p) for p, _ in KEYS])
def test_every_accepted_value_and_both_ends_of_every_range_run_through_evaluate(
    path, default, irm, capsys, tmp_path
):
    key = ".".join(path)
    texts = [_at_bound(key, "high"), _at_bound(key, "low")]
    for _, value in _cases(path, default):
        texts.append(_yaml(path, value))
    for text in texts:
        try:
            load_scenario(scenario_text=text)
        except ScenarioError:
            continue
        if path[0] == "irm":  # another map: a coarse one in a folder of this test
            text = text[:-1] + f", cache_dir: '{tmp_path}'"
            if path[1] != "position_step":
                text += ", position_step: 0.2"
            text += "}"
        assert _evaluate(capsys, tmp_path, text) < EPISODE_SECONDS, text
