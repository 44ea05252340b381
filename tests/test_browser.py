"""Every recording in a real browser (headless Chromium, offline): no console errors, and the
robot is on screen and moves between three animation times."""

import json
import re

import _chromium as browser
import numpy as np
import pytest

from drake_mm.cli import main
from drake_mm.config import Scenario
from drake_mm.methods import MethodContext, get_method
from drake_mm.recording import project
from drake_mm.scenes import sample_scenes

pytestmark = pytest.mark.browser


def _page_config(page: str) -> dict:
    return json.loads(re.search(r"var cfg = (\{.*?\});", page).group(1))


def _trace(method: str):
    sc = Scenario()
    runner = get_method(method).build(MethodContext(sc, 1.0, True, None))
    return runner.trace(sample_scenes(sc.sampler, 1, 1)[0], 1)


def _robot_box(cfg, base, size=0.6, height=1.3):
    """Pixel box (x0, y0, x1, y1) around the robot standing at a planar base pose."""
    pts = [
        [base[0] + dx, base[1] + dy, z]
        for dx in (-size, size)
        for dy in (-size, size)
        for z in (0.0, height)
    ]
    px = project(cfg["eye"], cfg["target"], np.array(pts), browser.WIDTH, browser.HEIGHT)
    return px[:, 0].min(), px[:, 1].min(), px[:, 0].max(), px[:, 1].max()


RECORDINGS = {
    "show": (["show", "--base-pose", "-0.95", "0", "0", "--seconds-per-solution", "0.5"], None),
    "show-plan": (["show-plan", "--method", "mnmm", "--seed", "1"], "mnmm"),
    "show-policy": (["show-policy", "--seed", "1"], "ours"),
}


@pytest.mark.parametrize("name", list(RECORDINGS))
def test_recording_plays_in_a_real_browser(name, tmp_path):
    import matplotlib.image as mpimg

    argv, method = RECORDINGS[name]
    html = tmp_path / f"{name}.html"
    assert main([*argv, "--html", str(html)]) == 0
    cfg = _page_config(html.read_text())
    # Loaded offline, every script ran and nothing went to the console as an error.
    dom = browser.dom(html, 0.5 * cfg["duration"])
    assert '<div id="drake-mm-status">ready; errors: 0</div>' in dom, dom[-2000:]
    assert re.search(r'<pre id="drake-mm-errors"></pre>', dom)
    duration = cfg["duration"]
    times = [0.15 * duration, 0.5 * duration, 0.9 * duration]
    shots = [
        mpimg.imread(browser.screenshot(html, t, tmp_path / f"{i}.png"))[..., :3]
        for i, t in enumerate(times)
    ]
    assert all(s.shape == (browser.HEIGHT, browser.WIDTH, 3) for s in shots)
    # Where the robot stands at each time (the same episode, run again: same seed).
    if method is None:
        bases = [np.array([-0.95, 0.0, 0.0])] * 3
    else:
        tr = _trace(method)
        steps = len(tr.base_poses) - 1
        bases = [tr.base_poses[min(int(t / tr.dt), steps)] for t in times]
    for a in range(2):
        boxes = [_robot_box(cfg, bases[a]), _robot_box(cfg, bases[a + 1])]
        for x0, y0, x1, y1 in boxes:  # on screen
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            assert 0 < cx < browser.WIDTH and 0 < cy < browser.HEIGHT, (name, boxes)
        x0 = int(max(0, min(b[0] for b in boxes)))
        y0 = int(max(0, min(b[1] for b in boxes)))
        x1 = int(min(browser.WIDTH, max(b[2] for b in boxes)))
        y1 = int(min(browser.HEIGHT, max(b[3] for b in boxes)))
        diff = np.abs(shots[a][y0:y1, x0:x1] - shots[a + 1][y0:y1, x0:x1]).sum(axis=-1)
        changed = float((diff > 0.15).mean())
        assert changed > 0.01, (name, a, changed)  # the robot moved inside its box
