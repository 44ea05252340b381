"""Every recording in a real browser (headless Chromium, offline): no console errors, the
robot on screen and moving between three animation times; and the story told right, read
back in the browser: one timeline that every robot ends together on, held; materials in the
legend's colours; the robot large at its grasp; no absolute path in the page."""

import json
import re

import _chromium as browser
import numpy as np
import pytest

from drake_mm.cli import main
from drake_mm.config import Scenario
from drake_mm.methods import MethodContext, get_method
from drake_mm.scenes import sample_scenes
from drake_mm.viz.recording import camera_at, project

pytestmark = pytest.mark.browser


def _page_config(page: str) -> dict:
    return json.loads(re.search(r"var cfg = (\{.*?\});", page).group(1))


def _trace(method: str):
    sc = Scenario()
    runner = get_method(method).build(MethodContext(scenario=sc))
    return runner.trace(sample_scenes(sc.sampler, 1, 1)[0], 1)


def _robot_box(cfg, base, t, size=0.6, height=1.3):
    """Pixel box (x0, y0, x1, y1) around the robot standing at a planar base pose, seen by
    the page's camera at time ``t``."""
    pts = [
        [base[0] + dx, base[1] + dy, z]
        for dx in (-size, size)
        for dy in (-size, size)
        for z in (0.0, height)
    ]
    eye, target = camera_at(cfg["camera"], t)
    px = project(eye, target, np.array(pts), browser.WIDTH, browser.HEIGHT)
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
        # The robot's box at both times, each seen by the camera of either time.
        boxes = [_robot_box(cfg, bases[i], times[j]) for i in (a, a + 1) for j in (a, a + 1)]
        for x0, y0, x1, y1 in (boxes[0], boxes[3]):  # on screen at its own time
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            assert 0 < cx < browser.WIDTH and 0 < cy < browser.HEIGHT, (name, boxes)
        x0 = int(max(0, min(b[0] for b in boxes)))
        y0 = int(max(0, min(b[1] for b in boxes)))
        x1 = int(min(browser.WIDTH, max(b[2] for b in boxes)))
        y1 = int(min(browser.HEIGHT, max(b[3] for b in boxes)))
        diff = np.abs(shots[a][y0:y1, x0:x1] - shots[a + 1][y0:y1, x0:x1]).sum(axis=-1)
        changed = float((diff > 0.15).mean())
        assert changed > 0.01, (name, a, changed)  # the robot moved inside its box


#: Read back in the browser: the animation's clips, each robot's pose and projected box, and
#: every material's colour, by scene-tree path (three.js reports colours as sRGB hex).
_STATE = """
var T = MeshCat.THREE, c = viewer.camera, el = viewer.renderer.domElement;
c.updateMatrixWorld();
var w = el.clientWidth, h = el.clientHeight;
function node(path) { return viewer.scene_tree.find(path.split('/').filter(Boolean)); }
var colours = {};
(function walk(n, path) {
  var o = n.object;
  if (path.endsWith('/<object>') && o && o.material && o.material.color) {
    colours[path.slice(0, -9)] = '#' + o.material.color.getHexString().toUpperCase();
  }
  Object.keys(n.children).forEach(function (k) { walk(n.children[k], path + '/' + k); });
})(viewer.scene_tree, '');
function box(prefix) {  // pixel box of the robot's meshes, clipped to the view
  var b = new T.Box3();
  ['mobile_base', 'ur5e', 'gripper'].forEach(function (m) {
    var o = node('/drake/' + prefix + '/' + m).object;
    o.updateMatrixWorld(true);
    b.expandByObject(o);
  });
  var xs = [], ys = [];
  [b.min.x, b.max.x].forEach(function (x) { [b.min.y, b.max.y].forEach(function (y) {
    [b.min.z, b.max.z].forEach(function (z) {
      var v = new T.Vector3(x, y, z).project(c);
      xs.push((v.x + 1) / 2 * w); ys.push((1 - v.y) / 2 * h);
    }); }); });
  var clip = function (v, hi) { return Math.min(Math.max(v, 0), hi); };
  return [clip(Math.min.apply(null, xs), w), clip(Math.min.apply(null, ys), h),
          clip(Math.max.apply(null, xs), w), clip(Math.max.apply(null, ys), h)];
}
var robots = {};
PREFIXES.forEach(function (p) {
  var v = new T.Vector3();
  node('/drake/' + p + '/mobile_base/base_link').object.getWorldPosition(v);
  robots[p] = {base: [v.x, -v.z, v.y], box: box(p)};  // the viewer's y up back to W
});
return {w: w, h: h, colours: colours, robots: robots,
        clips: viewer.animator.actions.map(function (a) { return a._clip.duration; }),
        time: viewer.animator.actions[0].time};
"""


def _state(html, t, prefixes):
    return browser.probe(html, t, _STATE.replace("PREFIXES", json.dumps(prefixes)))


def _legend(page: str) -> dict[str, str]:
    """{legend text: swatch colour} of the page's colour keys."""
    rows = re.findall(r'data-colour="(#[0-9A-Fa-f]{6})"></span></td><td>([^<]*)</td>', page)
    return {text: colour.upper() for colour, text in rows}


STORIES = {
    "show-plan": (["show-plan", "--method", "mnmm", "--seed", "1"], ["mnmm"]),
    "show-policy": (["show-policy", "--seed", "1"], ["ours"]),
    "compare-episode": (
        ["compare-episode", "--methods", "ours,mnmm", "--seed", "1", "--scene", "0"],
        ["ours", "mnmm"],
    ),
}


@pytest.mark.parametrize("name", list(STORIES))
def test_recording_tells_the_story_in_a_real_browser(name, tmp_path):
    from pathlib import Path

    from drake_mm.viz.recording import PROJECT_ROOT

    argv, methods = STORIES[name]
    html = tmp_path / f"{name}.html"
    assert main([*argv, "--html", str(html)]) == 0
    page = html.read_text()
    cfg = _page_config(page)
    traces = {m: _trace(m) for m in methods}  # the same episodes, run again (same seed)
    prefixes = [f"robot{k}_{m}" for k, m in enumerate(methods)]
    ends = {m: t.nav_time + t.manip_time for m, t in traces.items()}
    assert all(t.success for t in traces.values())

    # One timeline: every clip the browser plays runs to the same end, the longest episode
    # plus a hold of >= 1.5 s; at that end every robot stands at its own final pose.
    last = _state(html, cfg["duration"] - 0.05, prefixes)
    assert max(last["clips"]) - min(last["clips"]) < 1e-6
    assert min(last["clips"]) >= max(ends.values()) + 1.5 - 1 / 64
    for p, m in zip(prefixes, methods):
        np.testing.assert_allclose(
            last["robots"][p]["base"][:2], traces[m].base_poses[-1][:2], atol=1e-3
        )

    # What renders is what the legend shows: materials read back in the browser.
    legend = _legend(page)
    colours = last["colours"]
    for p, m in zip(prefixes, methods):
        base = legend[f"{m}: robot base, executed path (a dot per step)"]
        arm = legend[f"{m}: arm"]
        assert base != arm
        drawn = {k: v for k, v in colours.items() if k.startswith(f"/drake/{p}/")}
        base_meshes = [v for k, v in drawn.items() if "/mobile_base/" in k]
        arm_meshes = [v for k, v in drawn.items() if "/ur5e/" in k and "/_frames/" not in k]
        assert base_meshes and set(base_meshes) == {base}, (m, base_meshes, base)
        assert len(arm_meshes) >= 6 and set(arm_meshes) == {arm}, (m, arm_meshes, arm)
        dots = [v for k, v in colours.items() if k.startswith(f"/drake_mm/{p}/steps/")]
        assert dots and set(dots) == {base}
        plans = [v for k, v in colours.items() if k.startswith(f"/drake_mm/{p}/plan_")]
        assert len(plans) == len(traces[m].plans) and set(plans) <= {base}
    table = [v for k, v in colours.items() if re.match(r"/drake/robot0_[^/]+/table/", k)]
    obj = [
        v
        for k, v in colours.items()
        if re.match(r"/drake/robot0_[^/]+/object/", k) and "/_frames/" not in k  # no triads
    ]
    assert set(table) == {legend["table"]} and set(obj) == {legend["object (true pose)"]}
    # One colour per method on every page (the same method, the same swatch).
    assert len(
        {legend[f"{m}: robot base, executed path (a dot per step)"] for m in methods}
    ) == len(methods)

    # Framing: at its grasp each robot's projected box covers >= 10 % of the view; at t = 0
    # every robot's start is on screen.
    for p, m in zip(prefixes, methods):
        at = _state(html, ends[m], prefixes)
        x0, y0, x1, y1 = at["robots"][p]["box"]
        cover = (x1 - x0) * (y1 - y0) / (at["w"] * at["h"])
        assert cover >= 0.10, (m, cover)
    start = _state(html, 0.0, prefixes)
    for p in prefixes:
        x0, y0, x1, y1 = start["robots"][p]["box"]
        assert x1 - x0 > 5 and y1 - y0 > 5, (p, start["robots"][p])  # inside the view

    # No absolute path of this machine anywhere in the page's text.
    text = page[page.index('<div id="drake-mm-legend">') :]
    for root in {str(PROJECT_ROOT), str(tmp_path), str(Path.home())} - {"/"}:
        assert root not in text and root not in page.split("<script")[0], root
