"""CLI-argument fuzzing, generated from the parser: every typed flag of every subcommand,
given garbage, is a one-line error with exit status 2 (never a traceback, never a run)."""

import argparse

import pytest

from drake_mm.cli import build_parser, main

GARBAGE = [
    "abc",
    "nan",
    "",
    "1e999",
    "0x10",
    "1.5.2",
    "inf",
    "1e300",
]  # 1e300: finite, out of range


def _typed_flags():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.option_strings and action.type is not None:
                yield name, action.option_strings[-1], action.nargs


CASES = list(_typed_flags())


def test_the_generated_cases_cover_the_subcommands():
    names = {c[0] for c in CASES}
    assert {"evaluate", "train", "show-plan", "show-policy", "compare-episode", "ik"} <= names
    assert len(CASES) >= 25


@pytest.mark.parametrize("command, flag, nargs", CASES, ids=[f"{c} {f}" for c, f, _ in CASES])
def test_garbage_for_every_typed_flag_is_a_one_line_error(command, flag, nargs, capsys):
    n = nargs if isinstance(nargs, int) else 1
    for value in GARBAGE:
        rc = main([command, flag, *([value] * n)])
        err = capsys.readouterr().err.strip()
        assert rc == 2, (command, flag, value, rc, err)
        assert err and "\n" not in err and "Traceback" not in err, err
