"""One colour, marker and line style per method, for every recording, top view and report
figure, and the one colour conversion the Meshcat viewer needs.

Colours are sRGB hex strings (what CSS, matplotlib and a legend swatch mean by a colour). The
Meshcat viewer (three.js with colour management) reads a colour sent inside an object (a
material's hex) as sRGB, but a colour sent as a ``"color"`` property, and the per-vertex
colours of a point cloud, as *linear* values: :func:`viewer_rgba` and :func:`viewer_rgb255` are
the one place that conversion is made.

Base colours are Okabe & Ito's colour-blind-safe palette (https://jfly.uni-koeln.de/color/);
a method's variants (``-servo``, ``-3j``, ...) take a darker or lighter shade of its family's
colour and a marker and line style of their own, so no two methods share a style.
"""

import dataclasses as dc
import zlib
from collections.abc import Iterable

import numpy as np

OKABE_ITO = {
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "green": "#009E73",
    "purple": "#CC79A7",
    "orange": "#E69F00",
    "sky": "#56B4E9",
    "yellow": "#F0E442",
    "black": "#000000",
    "grey": "#999999",
}


@dc.dataclass(frozen=True)
class Style:
    """How one method is drawn everywhere.

    Attributes:
        colour: sRGB hex colour ("#RRGGBB") of its robot base, path, plans and curves.
        marker: matplotlib marker of its curves and points.
        linestyle: matplotlib line style of its curves.
    """

    colour: str
    marker: str
    linestyle: str = "-"

    def key(self) -> tuple[str, str, str]:
        return (self.colour.upper(), self.marker, self.linestyle)


METHOD_STYLES: dict[str, Style] = {
    # The learned methods: ours in blue (its variants in blues), the baselines apart.
    "ours": Style(OKABE_ITO["blue"], "o", "-"),
    "ours-3j": Style(OKABE_ITO["sky"], "o", "--"),
    "ours-nocheck": Style("#003D5F", "v", ":"),
    "ours-eager": Style("#5B8DB8", "P", "-."),
    "ours-noshaping": Style("#332288", "s", ":"),  # Fig. 6: without the arm-shaping reward
    "hrl": Style(OKABE_ITO["green"], "s", "-"),
    "cl": Style(OKABE_ITO["purple"], "D", "-"),
    # The planners: one family colour each, the servo variant darker and dashed.
    "pbp": Style(OKABE_ITO["orange"], "^", "-"),
    "pbp-servo": Style("#9C6B00", "^", "--"),
    "mdi": Style(OKABE_ITO["black"], "x", "-"),
    "mni": Style(OKABE_ITO["grey"], "<", "-"),
    "mni-servo": Style("#5F5F5F", "<", "--"),
    "mnmm": Style(OKABE_ITO["vermillion"], ">", "-"),
    "mnmm-servo": Style("#8F3F00", ">", "--"),
    # The reachability bound of the report, and the robot of ``drake-mm show`` (no method).
    "bound": Style("#B8A600", "*", ":"),
    "ik": Style("#8C9199", "o", "-"),
}

#: Styles for names with no entry above, in order of preference.
_SPARE_COLOURS = ("#882255", "#44AA99", "#332288", "#DDCC77", "#117733", "#AA4499")
_SPARE_MARKERS = "hpd*X8"

#: Colours of the scene and of the things a recording draws besides the robots.
SCENE = {
    "ghost": OKABE_ITO["green"],  # BP-Net's predicted grasp base pose
    "object": "#000000",  # the object's marker in a top view
    "grid": "#7F7F7F",
}


def method_style(name: str) -> Style:
    """The style of a method (a fixed one for every registered name, a deterministic spare
    one, from the name's CRC-32, for any other)."""
    key = name.lower()
    if key in METHOD_STYLES:
        return METHOD_STYLES[key]
    h = zlib.crc32(key.encode())
    return Style(
        _SPARE_COLOURS[h % len(_SPARE_COLOURS)], _SPARE_MARKERS[(h // 7) % len(_SPARE_MARKERS)]
    )


def figure_styles(names: Iterable[str]) -> dict[str, Style]:
    """{name: style} for the methods of one figure or page: every name its own
    :func:`method_style`, except that a name whose colour another name already took (only
    possible for unregistered names) gets the first spare style still free, so no two share
    one."""
    out: dict[str, Style] = {}
    for name in names:
        style = method_style(name)
        colours = {s.colour.upper() for s in out.values()}
        if style.colour.upper() in colours:
            keys = {s.key() for s in out.values()}
            spares = [
                Style(c, m, ls)
                for ls in ("-", "--", ":", "-.")
                for m in _SPARE_MARKERS
                for c in _SPARE_COLOURS
            ]
            free = [s for s in spares if s.colour.upper() not in colours] or [
                s for s in spares if s.key() not in keys
            ]
            style = free[0]
        out[name] = style
    return out


def srgb(colour: str) -> tuple[float, float, float]:
    """(r, g, b) in [0, 1] of an sRGB hex colour ("#RRGGBB")."""
    h = colour.lstrip("#")
    if len(h) != 6:
        raise ValueError(f"not a #RRGGBB colour: {colour!r}")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255)


def rgba(colour: str, alpha: float = 1.0) -> tuple[float, float, float, float]:
    """(r, g, b, a) in [0, 1], sRGB: what Meshcat's ``SetObject`` / ``SetLine`` take (the
    viewer reads a material's colour as sRGB)."""
    return (*srgb(colour), alpha)


def to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB components in [0, 1] to linear ones (IEC 61966-2-1, as three.js converts)."""
    c = np.asarray(c, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def viewer_rgba(colour: str, alpha: float = 1.0) -> list[float]:
    """The ``"color"`` property value that renders as ``colour``: linear (r, g, b), alpha."""
    return [*(float(v) for v in to_linear(np.array(srgb(colour)))), float(alpha)]


def viewer_rgb255(rgb: np.ndarray) -> np.ndarray:
    """Point-cloud vertex colours (uint8, shape (N, 3)) that render as the sRGB colours
    ``rgb`` (floats in [0, 1], shape (N, 3)): the viewer reads vertex colours as linear."""
    return np.round(255 * to_linear(np.clip(rgb, 0.0, 1.0))).astype(np.uint8)


def tint(colour: str, amount: float = 0.5) -> str:
    """``colour`` mixed with white (sRGB, ``amount`` of white): the arm of a method's robot."""
    r, g, b = (c + amount * (1.0 - c) for c in srgb(colour))
    return "#{:02X}{:02X}{:02X}".format(*(round(255 * v) for v in (r, g, b)))


def hex_of(rgb: Iterable[float]) -> str:
    """ "#RRGGBB" of (r, g, b) in [0, 1] (rounded as three.js's ``getHexString``)."""
    r, g, b = (round(255 * min(max(float(v), 0.0), 1.0)) for v in list(rgb)[:3])
    return f"#{r:02X}{g:02X}{b:02X}"
