"""The command line the lever scripts share: a policy folder, scenes of a seed, an output."""

import argparse
import json
from pathlib import Path

from drake_mm.config import Scenario, load_scenario
from drake_mm.scenes import Scene, sample_scenes


def parser(doc: str, seed: int, scenes: int) -> argparse.ArgumentParser:
    """``POLICY [--seed S] [--scenes N] [--out FILE.json]``, described by ``doc``'s first
    paragraph; a script adds its own flags to it."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("policy")
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument("--scenes", type=int, default=scenes)
    ap.add_argument("--out")
    return ap


def scenario_and_scenes(args: argparse.Namespace) -> tuple[Scenario, list[Scene]]:
    """The default scenario and ``--scenes`` scenes of ``--seed``."""
    sc = load_scenario()
    return sc, sample_scenes(sc.sampler, args.scenes, args.seed)


def write_record(record: dict, out: str | None) -> int:
    """Prints ``record`` as JSON and writes it to ``out`` (``--out``) if given; returns 0."""
    text = json.dumps(record, indent=2)
    print(text)
    if out:
        Path(out).write_text(text + "\n")
    return 0
