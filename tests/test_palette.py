"""One style per method everywhere: no two methods of a figure share a colour or a style, the
report's figures draw the palette's styles, and the viewer's colour conversion round-trips."""

import itertools
from importlib.metadata import entry_points

import numpy as np
import pytest

from drake_mm.viz.palette import (
    METHOD_STYLES,
    figure_styles,
    method_style,
    tint,
    to_linear,
    viewer_rgba,
)


def _registered() -> list[str]:
    names = [
        ep.name for g in ("drake_mm.methods", "drake_mm.bounds") for ep in entry_points(group=g)
    ]
    assert {"ours", "mnmm", "cl", "pbp"} <= set(names)
    return names


def test_every_registered_method_has_its_own_colour_and_style():
    names = _registered()
    assert set(names) <= set(METHOD_STYLES)  # a fixed style, the same on every page
    styles = figure_styles(names)
    for a, b in itertools.combinations(names, 2):
        assert styles[a].colour.upper() != styles[b].colour.upper(), (a, b)
        assert styles[a].key() != styles[b].key(), (a, b)
    assert figure_styles(names) == styles  # deterministic


def test_unregistered_names_never_share_a_figure_style():
    names = [f"m{i}" for i in range(12)]
    styles = figure_styles(["ours", *names])
    keys = [s.key() for s in styles.values()]
    assert len(set(keys)) == len(keys)
    assert method_style("m3") == method_style("m3")


def _drawn(monkeypatch, draw) -> list:
    """[(axes title, label, colour, marker, linestyle)] of the labelled lines of the figure
    ``draw()`` saves (the figure intercepted at savefig)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.colors import to_hex
    from matplotlib.figure import Figure

    seen = []

    def savefig(fig, *args, **kwargs):
        for k, ax in enumerate(fig.axes):
            for line in ax.get_lines():
                if not line.get_label().startswith("_"):
                    seen.append(
                        (
                            k,
                            line.get_label(),
                            to_hex(line.get_color()).upper(),
                            line.get_marker(),
                            line.get_linestyle(),
                        )
                    )

    monkeypatch.setattr(Figure, "savefig", savefig)
    draw()
    return seen


def test_noise_study_draws_each_method_in_its_palette_style(monkeypatch, tmp_path):
    from rl.repro.report import NOISE_SCALES, _plot_noise

    methods = ["ours", "ours-3j", "hrl", "cl", "pbp", "mdi", "mni", "mnmm"]
    rng = np.random.default_rng(0)
    noise = {
        f"{s:g}_{mode}": {m: {"success": rng.uniform(), "total": 30.0} for m in methods}
        for s in NOISE_SCALES
        for mode in ("replan", "noreplan")
    }
    lines = _drawn(monkeypatch, lambda: _plot_noise(noise, methods, tmp_path / "n.png"))
    assert len(lines) == 4 * len(methods)
    for k in range(4):
        panel = [ln for ln in lines if ln[0] == k]
        assert len({ln[2] for ln in panel}) == len(methods)  # no two share a colour
        assert len({ln[2:] for ln in panel}) == len(methods)
    ours = next(ln for ln in lines if ln[1] == "ours")
    cl = next(ln for ln in lines if ln[1] == "cl")
    assert ours[2:4] != cl[2:4]  # the best and the worst method look different
    for _, m, colour, marker, ls in lines:
        st = method_style(m)
        assert (colour, marker) == (st.colour.upper(), st.marker)
        assert ls == {"-": "-", "--": "--", ":": ":", "-.": "-."}[st.linestyle]


@pytest.mark.parametrize("colour", [s.colour for s in METHOD_STYLES.values()])
def test_viewer_colour_round_trips_to_the_swatch(colour):
    # three.js shows a linear colour as sRGB with the IEC 61966-2-1 curve (written out here
    # independently of drake_mm.viz.palette.to_linear).
    def to_srgb(c):
        return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)

    linear = np.array(viewer_rgba(colour)[:3])
    shown = "#" + "".join(f"{round(255 * v):02X}" for v in to_srgb(linear))
    assert shown == colour.upper()
    light = tint(colour)
    assert light != colour.upper() and np.all(to_linear(np.array([0.0, 1.0])) == [0.0, 1.0])
