"""Kept for the commands written in these READMEs: ``python results/sim2sim/compare.py RUN RUN
[--labels A,B] --out DIR`` is ``drake-mm sim2sim`` (:mod:`drake_mm.sim.compare`)."""

import sys

from drake_mm.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["sim2sim", *sys.argv[1:]]))
