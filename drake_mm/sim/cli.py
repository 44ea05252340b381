"""``drake-mm sim2sim``: evaluations of the same scenes side by side (registered with the
foundation's CLI through the ``drake_mm.commands`` entry point)."""

import argparse
from pathlib import Path

from drake_mm.cli import CliError, _finite_float


def cmd_sim2sim(args) -> int:
    from drake_mm.sim.compare import compare, write

    runs = list(args.runs)
    if args.labels:
        labels = [s.strip() for s in args.labels.split(",")]
    elif len(runs) == 2:
        labels = ["stepped", "simulator"]
    else:
        raise CliError("--labels: name each of the runs (comma-separated)")
    if len(labels) != len(runs):
        raise CliError(f"--labels: {len(runs)} names for {len(runs)} runs, got {args.labels!r}")
    result = compare(list(zip(labels, runs)), dt=args.dt)
    command = ["drake-mm", "sim2sim", *runs, "--labels", ",".join(labels), "--out", args.out]
    if args.dt != 1.5:
        command += ["--dt", f"{args.dt:g}"]
    record = {"command": " ".join(command), "runs": dict(zip(labels, runs))}
    text = write(result, labels, Path(args.out), record)
    print(text, end="")
    print(f"wrote {args.out}/table.md, summary.json")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Adds ``sim2sim`` to the ``drake-mm`` subcommands."""
    p = sub.add_parser(
        "sim2sim",
        help="evaluations of the same scenes side by side (stepped scene vs Drake's simulator)",
    )
    p.add_argument(
        "runs",
        nargs="+",
        metavar="RUN",
        help="drake-mm evaluate output folders of the same seed and noise (A+B joins folders)",
    )
    p.add_argument("--labels", help="a name per run, comma-separated (two runs: stepped,simulator)")
    p.add_argument("--dt", type=_finite_float, default=1.5, help="control step of the runs (s)")
    p.add_argument("--out", required=True, help="output folder (table.md, summary.json)")
    p.set_defaults(func=cmd_sim2sim)
