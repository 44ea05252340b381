"""The documentation stays true: the README fits on a screen and links every page of
``docs/``; every relative link resolves; the README's gymnasium example runs; the CLI reference
lists exactly the flags argparse has; the layout page names every module of the tree; the
README's headline table is the committed Table I.

Regenerate the ``--help`` blocks of ``docs/cli.md`` after changing the CLI with
``.venv/bin/python tests/test_docs.py --write-cli`` (the prose around them is kept).
"""

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
CLI_DOC = DOCS / "cli.md"
LAYOUT_DOC = DOCS / "layout.md"
#: Width the ``--help`` blocks of docs/cli.md are rendered at (argparse reads ``COLUMNS``).
HELP_COLUMNS = 100
#: ``<!-- help: NAME -->`` followed by a fenced text block: one subcommand's ``--help``.
HELP_BLOCK = re.compile(r"<!-- help: (?P<name>[\w-]+) -->\n```text\n(?P<body>.*?)\n?```", re.S)
#: An option line of argparse's help: its flags up to the help text ("  -q, --quiet  ...",
#: "  --x, --no-x", "  --steps N  ..."); :func:`_options` takes each long flag of one.
OPTION_LINE = re.compile(r"^ {2}(-[^\n]*?)(?: {2,}|$)", re.M)


def _options(text: str) -> set[str]:
    """Every long flag of the option lines of a rendered ``--help``."""
    return {f for head in OPTION_LINE.findall(text) for f in re.findall(r"--[\w-]+", head)}


LINK = re.compile(r"\]\((?!https?://|mailto:)(?P<path>[^)#\s]*)(?:#(?P<anchor>[^)\s]*))?\)")


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    from drake_mm.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _help(parser: argparse.ArgumentParser) -> str:
    """``drake-mm NAME --help`` as it prints at :data:`HELP_COLUMNS` columns."""
    before = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_COLUMNS + 2)  # argparse keeps two columns free
    try:
        return parser.format_help().rstrip()
    finally:
        if before is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = before


def write_cli_reference() -> None:
    """Rewrites every ``--help`` block of docs/cli.md from argparse (the prose is kept)."""
    commands = _subcommands()

    def render(m: re.Match) -> str:
        return f"<!-- help: {m['name']} -->\n```text\n{_help(commands[m['name']])}\n```"

    CLI_DOC.write_text(HELP_BLOCK.sub(render, CLI_DOC.read_text()))


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: of the rendered text, lower case, punctuation but
    ``-`` and ``_`` dropped, spaces as ``-``. Code spans keep their underscores; outside them an
    underscore or asterisk that opens or closes emphasis is markup, not text."""
    parts = re.split(r"(`[^`]*`)", heading.strip())
    text = "".join(
        part[1:-1] if part.startswith("`") else re.sub(r"\*|(?<!\w)_+|_+(?!\w)", "", part)
        for part in parts
    )
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {_slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md")), ROOT / "results/comparison/README.md"]


def _tracked() -> list[str]:
    done = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip("not a git checkout")
    return done.stdout.split()


@pytest.mark.parametrize(
    ("heading", "anchor"),
    [  # by hand, from GitHub's rule above (the first two are headings of README and learning.md)
        (
            "The scene (defaults, `drake_mm/scenarios/default.yaml`)",
            "the-scene-defaults-drake_mmscenariosdefaultyaml",
        ),
        ("The default training: issue 19's lever set", "the-default-training-issue-19s-lever-set"),
        ("*Why* the _servo_ runs", "why-the-servo-runs"),
        ("snake_case outside code", "snake_case-outside-code"),
    ],
)
def test_heading_anchors_are_githubs(heading, anchor):
    assert _slug(heading) == anchor


def test_readme_fits_on_a_screen_and_links_every_docs_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    pages = sorted(DOCS.glob("*.md"))
    assert pages
    for page in pages:
        assert f"(docs/{page.name}" in text, f"README does not link docs/{page.name}"
    assert "(docs/recordings.md)" in text  # the Recordings link other pages point to


def test_the_readme_keeps_the_two_set_up_commands():
    """``.ci/run`` and tests/test_ci_setup.py rely on the README's test command."""
    text = README.read_text()
    assert "make demo   # creates .venv" in text and "make test   # creates .venv" in text


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    for m in LINK.finditer(text):
        target = (page.parent / m["path"]).resolve() if m["path"] else page
        assert target.exists(), f"{page.name}: broken link {m['path']}"
        if m["anchor"] and target.suffix == ".md":
            assert m["anchor"] in _anchors(target), f"{page.name}: no #{m['anchor']} in {target}"


def test_the_readme_gymnasium_example_runs():
    """The README's five lines: register, make every environment, run the shipped policy."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    code = next(b for b in blocks if "register_envs()" in b)
    for env_id in ("PreGrasp-v0", "PreGrasp{layer}-v0", "LayeredPolicy", "policy.act(obs)"):
        assert env_id in code
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    success, manip_time = done.stdout.split()[-2:]
    assert success in ("True", "False") and float(manip_time) >= 0


def test_the_cli_reference_lists_every_subcommand_and_flag():
    """docs/cli.md has one ``--help`` block per subcommand whose option lines are exactly
    argparse's (regenerate with ``python tests/test_docs.py --write-cli``)."""
    commands = _subcommands()
    blocks = {m["name"]: m["body"] for m in HELP_BLOCK.finditer(CLI_DOC.read_text())}
    assert sorted(blocks) == sorted(commands), "run: python tests/test_docs.py --write-cli"
    for name, parser in commands.items():
        documented = _options(blocks[name])
        actual = {s for a in parser._actions for s in a.option_strings if s.startswith("--")}
        assert documented == actual, (
            f"drake-mm {name}: docs/cli.md lacks {sorted(actual - documented)}, has stale "
            f"{sorted(documented - actual)}; run: python tests/test_docs.py --write-cli"
        )


def test_the_option_line_pattern_reads_argparse_help():
    """The pattern the reference is compared with finds every flag of a rendered help."""
    p = argparse.ArgumentParser(prog="x")
    p.add_argument("--alpha", help="a " * 80)
    p.add_argument("--beta-gamma", nargs=2, metavar=("A", "B"))
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--delta", action=argparse.BooleanOptionalAction, help="d")
    assert _options(_help(p)) == {
        "--help", "--alpha", "--beta-gamma", "--quiet", "--delta", "--no-delta"
    }  # fmt: skip


def _layout_entries() -> list[str]:
    rows = [line for line in LAYOUT_DOC.read_text().splitlines() if line.startswith("| `")]
    return [p for row in rows for p in re.findall(r"`([^`\s]+)`", row.split("|")[1])]


def test_the_layout_page_matches_the_tree():
    """Every path the layout table names is in the tree, and every module of the three
    packages (and every top-level folder of code) is named, by itself or by its folder."""
    tracked = _tracked()
    folders = {str(Path(f).parent) + "/" for f in tracked} | {
        "/".join(Path(f).parts[:k]) + "/" for f in tracked for k in range(1, len(Path(f).parts))
    }
    entries = _layout_entries()
    assert entries
    for entry in entries:
        assert entry in tracked or entry in folders, (
            f"docs/layout.md names {entry}: not in the tree"
        )
    named_folders = [e for e in entries if e.endswith("/")]
    modules = [
        f
        for f in tracked
        if f.endswith(".py")
        and f.split("/")[0] in ("drake_mm", "optimization", "rl", "benchmarks", "examples")
        and not f.endswith("__init__.py")
    ]
    for module in modules:
        assert module in entries or any(module.startswith(d) for d in named_folders), (
            f"docs/layout.md does not name {module}"
        )
    for top in ("models/", "tests/", "benchmarks/", "examples/", "results/"):
        assert any(e.startswith(top) for e in entries), f"docs/layout.md does not name {top}"


def _table(text: str) -> dict[str, list[str]]:
    """Method (first word of the first cell, upper case) -> the other cells, of every row of
    the first Markdown table with a 'Method' header in ``text``."""
    rows: dict[str, list[str]] = {}
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| Method |"))
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip().replace("**", "") for c in line.strip("|").split("|")]
        rows[cells[0].split()[0].upper()] = cells[1:]
    return rows


def _close(shown: str, measured: str) -> bool:
    """``shown`` is ``measured`` (a mean, or 'mean ± std') rounded to ``shown``'s digits."""
    shown, measured = shown.split(" ± ")[0], measured.split(" ± ")[0]
    if "–" in (shown, measured):
        return shown == measured
    digits = len(shown.split(".")[1]) if "." in shown else 0
    return abs(float(shown) - float(measured)) <= 0.5 * 10**-digits + 1e-9


def test_the_readme_headline_table_is_the_committed_table_i():
    """The README's Table I is the committed report's (`results/report/table1/`), row for row;
    of the `-servo` planners it shows MNMM's and leaves PBP's and MNI's to the report."""
    shown = _table(README.read_text())
    measured = _table((ROOT / "results/report/table1/table.md").read_text())
    assert set(shown) <= set(measured)
    assert set(measured) - set(shown) == {"PBP-SERVO", "MNI-SERVO"}
    for method, cells in shown.items():
        for s, m in zip(cells, measured[method], strict=True):
            assert _close(s, m), f"README's {method}: {s} against results/report/table1: {m}"


if __name__ == "__main__":
    if sys.argv[1:] != ["--write-cli"]:
        sys.exit("usage: python tests/test_docs.py --write-cli")
    write_cli_reference()
