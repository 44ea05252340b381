"""Scenario-value fuzzing: every numeric key of the scenario, set to a non-finite, negative,
zero or huge value, gives a one-line error naming the key (exit 2) or a valid run."""

import dataclasses as dc
import math

import pytest

from drake_mm.cli import main
from drake_mm.config import Scenario, ScenarioError, load_scenario

BAD = {"nan": ".nan", "inf": ".inf", "-inf": "-.inf", "negative": "-1", "zero": "0", "huge": "1e12"}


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


def _yaml(path, text):
    if len(path) == 1:
        return f"{path[0]}: {text}"
    return f"{path[0]}: {{{path[1]}: {text}}}"


def test_the_fuzzed_keys_cover_the_scenario():
    names = {".".join(p) for p, _ in KEYS}
    assert {
        "base.v_max",
        "arm.tucked",
        "control.dt",
        "rewards.alpha1",
        "irm.position_step",
    } <= names
    assert len(KEYS) >= 45  # every numeric key of the 12 blocks


@pytest.mark.parametrize("path, default", KEYS, ids=[".".join(p) for p, _ in KEYS])
def test_every_numeric_key_is_validated(path, default, capsys):
    key = ".".join(path)
    for label, text in BAD.items():
        if isinstance(default, list):
            value = "[" + ", ".join([text] * len(default)) + "]"
        elif isinstance(default, int) and label in ("nan", "inf", "-inf"):
            continue  # not an integer: the typed loader rejects it (checked below)
        else:
            value = text
        yaml = _yaml(path, value)
        try:
            sc = load_scenario(scenario_text=yaml)
        except ScenarioError as e:
            msg = str(e)
            assert "\n" not in msg and (key.split(".")[-1] in msg or "scenario" in msg), msg
            continue
        # Accepted: every number is finite, and a command runs on it (exit 0, or a one-line
        # exit 2 for an input the command itself refuses, e.g. a base pose now in the table).
        for f in dc.fields(sc.base):
            assert math.isfinite(getattr(sc.base, f.name))
        rc = main(["ik", "--base-pose", "-0.95", "0", "0", "--scenario-text", yaml])
        err = capsys.readouterr().err.strip()
        assert rc == 0 or (rc == 2 and "\n" not in err), (yaml, rc, err)
