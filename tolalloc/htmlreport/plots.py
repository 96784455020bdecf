"""The report's figures as SVG text, or as PNG bytes for the PDF (each function's ``dpi``;
matplotlib, no screen, no global state).

Every figure is drawn on its own :class:`matplotlib.figure.Figure` (the object API, not pyplot)
inside :func:`matplotlib.rc_context` with its text as SVG text in DejaVu Sans, then Verdana,
then the viewer's sans-serif (``svg.fonttype: none``: text drawn as paths wrote each glyph's
outline into every figure and a reference per character, two thirds of a figure's bytes and
most of a batch report's; the PDF's PNG figures are drawn with matplotlib's own
DejaVu Sans), a fixed ``svg.hashsalt`` and no date in the metadata, so the same numbers give
the same bytes. Every text is plain (``text.parse_math``
off: a ``$`` from a file is a dollar sign) and a label is cut for display
(:func:`.formatting.shown`). The figures plot the document's numbers as they are; the only
curve computed here is the fitted normal of the histogram, the density of N(mean, std) of
the samples scaled to counts (samples x bin width x density), and for a measured row's
parts the normals with their overall and within sigma, scaled the same way (the fitted
skewed law's density, the probability plot's scores and band and the I-MR chart's limits
come from tolalloc.capability).
"""
from __future__ import annotations

import io
import math
import re
from collections.abc import Sequence

import matplotlib
import numpy as np

matplotlib.use("Agg")  # no display; the SVG canvas is used for saving
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402
from PIL import Image  # noqa: E402

from .formatting import LABEL_CHARACTERS, shown  # noqa: E402

#: colours: inside the window, outside it, limits, the fitted curve, neutral
INSIDE = "#4C78A8"
OUTSIDE = "#C0392B"
TAIL = "#F6D5D1"
LIMIT = "#7B241C"
FIT = "#222222"
MUTED = "#B8C4D6"
ACCENT = "#E07B39"
WIDTH = 7.0  # inches: the A4 text width at 15 mm margins is 7.1 in
#: a figure shown beside another (report.css .figrow: half the text width, 3.5 in on A4):
#: drawn this wide so that its 8.5 pt text prints at about 6 pt, not 4
HALF_WIDTH = 4.8

_STYLE = {
    "svg.fonttype": "none",
    "svg.hashsalt": "tolalloc-report",
    "font.family": "DejaVu Sans",   # matplotlib's bundled font: the layout's metrics
    "font.size": 8.5,
    "axes.titlesize": 9.5,
    "axes.labelsize": 8.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#E3E3E3",
    "grid.linewidth": 0.6,
    "legend.fontsize": 7.8,
    "legend.frameon": False,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    # every label is plain text: an ID or unit from a file such as '$\sqrt[$' is not read
    # as mathtext (which would fail the figure), nor as TeX
    "text.parse_math": False,
    "text.usetex": False,
}


def _label(text) -> str:
    """A label from a file as drawn: cut to :data:`LABEL_CHARACTERS` (plain text: _STYLE)."""
    return shown(text, LABEL_CHARACTERS)


#: a tick label beside a bar of a half-width figure (an ID): one of 80 characters was wider
#: than the figure and the constrained layout collapsed the axes to nothing (40 still fit)
TICK_LABEL_CHARACTERS = 32


def _tick_label(text) -> str:
    """An ID or name from a file as a tick label: cut to :data:`TICK_LABEL_CHARACTERS`."""
    return shown(text, TICK_LABEL_CHARACTERS)


def _percent(value: float, position=None) -> str:
    """A percent axis's tick label with the decimals its tick needs (up to 4): the ticks of a
    0 .. 15 % axis sit at 2.5 % steps, which a fixed 0 decimals printed as 2 %, 8 %, 12 %."""
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return f"{'0' if text == '-0' else text}%"


#: the metadata matplotlib writes by default, left out (no date: the same numbers give the
#: same bytes; no creator or format block: bytes every figure would repeat)
_NO_METADATA = {"Date": None, "Creator": None, "Format": None, "Type": None}
_DECIMALS = 2   # coordinates in pt (1/72 in): 0.01 pt is far below a printer's dot

_ATTRIBUTE = re.compile(r'(?<= )(d|x|y|width|height|transform)="([^"]*)"')
_GROUP = re.compile(r'<g id="[^"]*">\n|</g>\n|<g[ >]')
_NUMBER = re.compile(r"-?\d+\.\d{3,}")
_COMMENT = re.compile(r"<!--.*?-->\s*", re.DOTALL)
_STYLE_ATTRIBUTE = re.compile(r' style="([^"]*)"')
#: the font the SVG names, the last of a declaration (matplotlib names only the one it measured
#: the text with: ``font-family: 'DejaVu Sans'``, before 3.8 ``font: 8px 'DejaVu Sans'``)
_FONT = re.compile(r"'DejaVu Sans'(?=;|$)")
#: DejaVu Sans where the viewer has it, else Verdana (the nearest widths: DejaVu Sans descends
#: from Bitstream Vera, drawn to Verdana's proportions), else the viewer's sans-serif
_FONTS = "'DejaVu Sans', Verdana, sans-serif"
_SCALE = re.compile(r"scale\([^)]*\)")


def _rounded(match: re.Match) -> str:
    text = f"{float(match.group()):.{_DECIMALS}f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def _coordinates(match: re.Match) -> str:
    """An attribute with its coordinates rounded to :data:`_DECIMALS` (a ``scale()`` keeps
    its digits: it multiplies every coordinate under it) and a path's commands joined to
    their numbers."""
    name, value = match.groups()
    scales = _SCALE.findall(value)
    value = _NUMBER.sub(_rounded, _SCALE.sub("\0", value))
    for scale in scales:
        value = value.replace("\0", scale, 1)
    if name == "d":
        value = re.sub(r" ?([A-Za-z]) ?", r"\1", " ".join(value.split()))
    elif name == "transform":   # translate(x y) alone: a <use>'s x and y, shorter
        if re.fullmatch(r"rotate\(-?0 \S+ \S+\)", value):  # a text's turn by 0 degrees
            return ""
        moved = re.fullmatch(r"translate\((\S+) (\S+)\)", value)
        if moved:
            x, y = moved.groups()
            return f'x="{x}"' + (f' y="{y}"' if y != "0" else "")
    return f'{name}="{value}"'


def _unwrapped():
    """A replacement for :data:`_GROUP` that drops the groups matplotlib writes only to name
    an artist (``<g id="patch_3">``: nothing refers to them) with their closing tags."""
    dropped: list[bool] = []

    def replace(match: re.Match) -> str:
        tag = match.group()
        if tag.startswith("</g>"):
            return "" if dropped.pop() else tag
        dropped.append(tag.startswith('<g id="'))
        return "" if dropped[-1] else tag

    return replace


def _compact(svg: str) -> str:
    """matplotlib's SVG drawn the same in fewer bytes: no XML prolog, DOCTYPE or comments
    (the comments repeat the labels' text), coordinates rounded (:func:`_coordinates`), the
    glyph ids shortened and each distinct inline style written once as a class."""
    svg = svg[svg.index("<svg"):]
    svg = _COMMENT.sub("", svg)
    svg = re.sub(r"\n\s*", "\n", svg)
    svg = _ATTRIBUTE.sub(_coordinates, svg).replace('" >', '">')  # a dropped transform
    svg = re.sub(r'(id="|#)DejaVuSans-', r"\1g", svg)
    svg = _GROUP.sub(_unwrapped(), svg)
    classes: dict[str, str] = {}

    def shared(match: re.Match) -> str:
        style = match.group(1)
        name = classes.setdefault(style, f"s{len(classes)}")
        return f' class="{name}"'

    svg = _STYLE_ATTRIBUTE.sub(shared, svg)
    rules = "".join(f".{name}{{{_FONT.sub(_FONTS, style)}}}"
                    for style, name in classes.items())
    return svg.replace("</style>", rules + "</style>", 1)


def _image(figure: Figure, dpi: int | None) -> str | bytes:
    """The figure as compact SVG text (:func:`_compact`), or with ``dpi`` as PNG bytes (for
    the PDF: WeasyPrint draws an SVG's thousands of paths and glyphs in Python, about 1 s of
    CPU for the RV sample's figures), at the size it was made: no ``bbox_inches='tight'``,
    whose measuring pass the constrained layout makes needless (it already fits the labels
    inside the figure; matplotlib's layout pass, with drawing disabled, and the one drawing
    pass remain). The PNG is RGB, without the alpha channel of matplotlib's own PNG (the
    figure is opaque), at zlib level 1: WeasyPrint decodes every PNG and compresses it again
    for the PDF, an RGBA one as two images (the colours and the alpha as a soft mask), so an
    alpha channel and a tighter compression here cost CPU twice (about 0.1 s of the RV
    sample's 0.5 s of figures and 0.05 s of WeasyPrint's writing) and leave the PDF as it
    was."""
    with matplotlib.rc_context(_STYLE):
        if dpi is not None:
            figure.set_dpi(dpi)
            canvas = FigureCanvasAgg(figure)
            canvas.draw()
            width, height = canvas.get_width_height()
            pixels = Image.frombuffer("RGBA", (width, height), canvas.buffer_rgba(), "raw",
                                      "RGBA", 0, 1).convert("RGB")
            binary = io.BytesIO()
            pixels.save(binary, format="png", compress_level=1)
            return binary.getvalue()
        buffer = io.StringIO()
        figure.savefig(buffer, format="svg", metadata=_NO_METADATA)
    return _compact(buffer.getvalue())


def _figure(height: float, width: float = HALF_WIDTH) -> Figure:
    with matplotlib.rc_context(_STYLE):
        figure = Figure(figsize=(width, height), layout="constrained")
    return figure


def histogram(edges: Sequence[float], counts: Sequence[int], lower: float | None,
              upper: float | None, mean: float | None, std: float | None, unit: str,
              bands: str | None = None, *, dpi: int | None = None) -> str | bytes:
    """The simulated output: bars inside the window in blue, outside it in red (a bin across
    a limit split at the limit), the tails beyond the limits shaded, the limits drawn and the
    normal N(mean, std) scaled to the counts."""
    unit, bands = _label(unit), bands and _label(bands)
    with matplotlib.rc_context(_STYLE):
        figure = _figure(2.7)
        ax = figure.add_subplot()
        samples = sum(counts)
        cuts = sorted({*edges, *(v for v in (lower, upper)
                                 if v is not None and edges[0] < v < edges[-1])})
        # each piece keeps the count of the bin it lies in (a bar split at a limit); the pieces
        # inside the window and those outside it are each one filled step outline, not a
        # rectangle per piece: the same pixels, a sixth fewer instructions for the RV sample's
        # PNG (callgrind) and a quarter fewer bytes of SVG
        inside_heights, outside_heights = [], []
        k = 0
        for a, b in zip(cuts[:-1], cuts[1:]):
            while k < len(counts) - 1 and a >= edges[k + 1]:
                k += 1
            centre = 0.5 * (a + b)
            inside = ((lower is None or centre >= lower) and (upper is None or centre <= upper))
            inside_heights.append(counts[k] if inside else 0)
            outside_heights.append(0 if inside else counts[k])
        span = edges[-1] - edges[0]
        low_x = min([edges[0]] + [v for v in (lower,) if v is not None]) - 0.04 * span
        high_x = max([edges[-1]] + [v for v in (upper,) if v is not None]) + 0.04 * span
        ax.set_xlim(low_x, high_x)
        top = max(counts) * 1.18 if counts else 1
        if mean is not None and std and std > 0 and samples:
            width = (edges[-1] - edges[0]) / len(counts)
            xs = [low_x + (high_x - low_x) * i / 400 for i in range(401)]
            z = [(x - mean) / std for x in xs]  # z * z, not z ** 2: inf, never an OverflowError
            ys = [samples * width * math.exp(-0.5 * (u * u)) / (std * math.sqrt(2 * math.pi))
                  for u in z]
            if all(math.isfinite(y) for y in ys):  # a fit far narrower than a bin is not drawn
                ax.plot(xs, ys, color=FIT, linewidth=1.1,
                        label=f"normal fit N({mean:.4f}, {std:.4f}²)")
                top = max(top, max(ys) * 1.12)
        # drawn under the fit line (patches below lines) and listed after it in the legend
        ax.stairs(inside_heights, cuts, fill=True, color=INSIDE, linewidth=0,
                  label="inside the window")
        ax.stairs(outside_heights, cuts, fill=True, color=OUTSIDE, linewidth=0,
                  label="outside the window")
        ax.set_ylim(0, top)
        # the labels inside the window, beside their line, so they never leave the axes
        for value, name, side in ((lower, "lower limit", "left"), (upper, "upper limit", "right")):
            if value is None:
                continue
            if name == "lower limit":
                ax.axvspan(low_x, value, color=TAIL, zorder=0, linewidth=0)
            else:
                ax.axvspan(value, high_x, color=TAIL, zorder=0, linewidth=0)
            ax.axvline(value, color=LIMIT, linewidth=1.3, linestyle="--")
            ax.annotate(f" {name} {value:g} ", (value, top), xytext=(0, -2),
                        textcoords="offset points", ha=side, va="top", color=LIMIT,
                        fontsize=7.8)
        ax.set_xlabel(f"output [{unit}]")
        ax.set_ylabel(f"count of {samples:,} samples")
        ax.set_title("Simulated output" + (f" ({bands} bands)" if bands else ""), loc="left")
        figure.legend(loc="outside lower center", ncols=3, fontsize=7.5, columnspacing=1.2)
        ax.grid(axis="x", visible=False)
        return _image(figure, dpi)


def pareto(labels: Sequence[str], shares: Sequence[float], title: str, what: str, *,
           dpi: int | None = None) -> str | bytes:
    """Horizontal Pareto: one bar per row (largest first, top to bottom), the cumulative share
    as a line on the top axis."""
    labels = [_tick_label(label) for label in labels]
    with matplotlib.rc_context(_STYLE):
        n = len(labels)
        figure = _figure(0.9 + 0.22 * max(n, 3))
        ax = figure.add_subplot()
        positions = list(range(n))
        colours = [MUTED if label.startswith("others (") else INSIDE for label in labels]
        ax.barh(positions, [100 * s for s in shares], color=colours, height=0.7)
        ax.set_yticks(positions, labels)
        ax.invert_yaxis()
        ax.set_ylim(n - 0.5, -0.5)
        ax.xaxis.set_major_formatter(FuncFormatter(_percent))
        ax.set_xlabel(what)
        ax.grid(axis="y", visible=False)
        cumulative, total = [], 0.0
        for s in shares:
            total += s
            cumulative.append(100 * total)
        twin = ax.twiny()
        twin.plot(cumulative, positions, color=ACCENT, marker="o", markersize=3,
                  linewidth=1.2)
        # total Sobol indices sum to more than 1 where rows interact
        twin.set_xlim(0, max(105, 1.02 * max(cumulative, default=0)))
        twin.xaxis.set_major_formatter(FuncFormatter(_percent))
        twin.set_xlabel("cumulative share", color=ACCENT)
        twin.tick_params(axis="x", colors=ACCENT)
        twin.spines["top"].set_visible(True)
        twin.spines["top"].set_color(ACCENT)
        twin.grid(False)
        ax.set_xlim(0, max(100 * max(shares, default=0) * 1.1, 1))
        # at the figure's left edge, not the axes': long row labels push the axes right, and
        # a title from there ran past the figure's right edge
        figure.suptitle(title, x=0.01, ha="left", fontsize=matplotlib.rcParams["axes.titlesize"],
                        fontweight=matplotlib.rcParams["axes.titleweight"])
        return _image(figure, dpi)


def stages(names: Sequence[str], worst: Sequence[tuple[float, float] | None],
           simulated: Sequence[tuple[float, float, float] | None], unit: str,
           simulated_bands: str | None, *, dpi: int | None = None) -> str | bytes:
    """Per stage: the worst-case range of the workbook bands (light) and the Monte Carlo
    min .. max with its mean (dark, of the simulated bands)."""
    names, unit = [_tick_label(name) for name in names], _label(unit)
    with matplotlib.rc_context(_STYLE):
        figure = _figure(1.1 + 0.42 * len(names))
        ax = figure.add_subplot()
        for i, (wc, mc) in enumerate(zip(worst, simulated)):
            if wc is not None:
                ax.barh(i, wc[1] - wc[0], left=wc[0], height=0.55, color=MUTED,
                        label="worst case (workbook bands)" if i == 0 else None)
            if mc is not None:
                ax.barh(i, mc[2] - mc[0], left=mc[0], height=0.22, color=INSIDE,
                        label=(f"Monte Carlo min .. max ({simulated_bands} bands)"
                               if i == 0 else None))
                ax.plot([mc[1]], [i], marker="|", markersize=11, color=FIT,
                        label="Monte Carlo mean" if i == 0 else None, linestyle="none")
        ax.axvline(0, color="#888888", linewidth=0.8)
        ax.set_yticks(range(len(names)), names)
        ax.invert_yaxis()
        ax.set_xlabel(f"output [{unit}]")
        ax.grid(axis="y", visible=False)
        figure.legend(loc="outside lower center", ncols=2, fontsize=7.4)
        ax.set_title("Stage contributions", loc="left")
        return _image(figure, dpi)


def profile(curve_phi_deg: Sequence[float], curve_clearance: Sequence[float],
            target_phi_deg: Sequence[float] | None, target: Sequence[float] | None,
            *, dpi: int | None = None) -> str | bytes:
    """The optimum's normal clearance along the mesh [mm] against phi [deg], the target at
    the sample points."""
    with matplotlib.rc_context(_STYLE):
        figure = _figure(2.4)
        ax = figure.add_subplot()
        ax.plot(curve_phi_deg, curve_clearance, color=INSIDE, linewidth=1.5,
                label="clearance of the optimum")
        if target is not None and target_phi_deg is not None:
            if len(target) > 40:
                ax.plot(target_phi_deg, target, color=ACCENT, linewidth=1.1, linestyle="--",
                        label="target")
            else:
                ax.plot(target_phi_deg, target, color=ACCENT, marker="o", markersize=4,
                        linestyle="none", label="target")
        ax.set_xlim(0, 180)
        ax.set_xticks(range(0, 181, 30))
        ax.set_xlabel("phi [deg]")
        ax.set_ylabel("clearance [mm]")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3f}"))
        ax.legend(loc="best")
        ax.set_title("Cycloid profile: normal clearance along the mesh", loc="left")
        return _image(figure, dpi)


def batch_yields(labels: Sequence[str], yields: Sequence[float],
                 intervals: Sequence[tuple[float, float] | None], target: float | None,
                 *, dpi: int | None = None) -> str | bytes:
    """Yield per supplier with its 95 % interval (lowest first, top to bottom), the yield
    target as a line."""
    labels = [_tick_label(label) for label in labels]
    with matplotlib.rc_context(_STYLE):
        n = len(labels)
        figure = _figure(0.9 + 0.32 * max(n, 2), WIDTH)
        ax = figure.add_subplot()
        positions = list(range(n))
        for i, (y, interval) in enumerate(zip(yields, intervals)):
            colour = OUTSIDE if target is not None and interval and interval[1] < target else (
                INSIDE if target is None or (interval and interval[0] >= target) else ACCENT)
            if interval:
                ax.plot([100 * interval[0], 100 * interval[1]], [i, i], color=colour,
                        linewidth=2.4, solid_capstyle="butt")
            ax.plot([100 * y], [i], marker="o", color=colour, markersize=5)
        low = min([100 * (iv[0] if iv else y) for y, iv in zip(yields, intervals)]
                  + ([100 * target] if target is not None else []))
        if target is not None:
            ax.axvline(100 * target, color=LIMIT, linestyle="--", linewidth=1.1)
            ax.annotate(f" target {100 * target:g} %", (100 * target, -0.5), ha="right",
                        va="top", color=LIMIT, fontsize=7.5, xytext=(-2, 0),
                        textcoords="offset points")
        ax.set_xlim(max(0.0, low - 0.08 * (100 - low) - 0.5), 100.5)
        ax.set_yticks(positions, labels)
        ax.set_ylim(n - 0.5, -0.9)
        ax.xaxis.set_major_formatter(FuncFormatter(_percent))
        ax.set_xlabel("Monte Carlo yield with its 95 % interval")
        ax.grid(axis="y", visible=False)
        ax.set_title("Yield per supplier", loc="left")
        return _image(figure, dpi)


#: the half figure of the capability section: two side by side on a page, one on a phone
CAPABILITY_HALF_WIDTH = 3.5
#: the percent ticks of the normal probability plot
PROBABILITY_TICKS = (1, 5, 10, 20, 30, 50, 70, 80, 90, 95, 99)


def _normal_curve(xs, mean: float, sigma: float, scale: float) -> list[float] | None:
    """The density of N(mean, sigma^2) at ``xs`` times ``scale``; None without a spread or
    where it is not finite (a fit far narrower than the axis)."""
    if not sigma > 0:
        return None
    ys = [scale * math.exp(-0.5 * (u * u)) / (sigma * math.sqrt(2 * math.pi))
          for u in ((x - mean) / sigma for x in xs)]
    return ys if all(math.isfinite(y) for y in ys) else None


def capability_histogram(values: Sequence[float], lower: float | None, upper: float | None,
                         target: float | None, mean: float, std: float, within: float | None,
                         unit: str, fit_label: str | None = None, fit_density=None,
                         *, dpi: int | None = None) -> str | bytes:
    """The measured parts of one row as Minitab's Capability Sixpack draws them: their
    histogram, LSL / USL / target, and the normal densities with the overall (solid) and
    within (dashed) sigma scaled to the counts, with the fitted skewed law's (``fit_density``,
    a function of x in the values' unit) where the Monte Carlo draws one."""
    unit = _label(unit)
    x = np.asarray(values, dtype=float)
    with matplotlib.rc_context(_STYLE):
        figure = Figure(figsize=(CAPABILITY_HALF_WIDTH, 2.6), layout="constrained")
        ax = figure.add_subplot()
        if np.ptp(x) > 0:
            edges = np.histogram_bin_edges(x, bins=max(5, min(25, math.ceil(math.sqrt(x.size)) + 1)))
        else:  # one value: one bar a tenth of the window (or of the value) wide
            half = 0.05 * ((upper - lower) if None not in (lower, upper) else abs(x[0]) or 1.0)
            edges = np.array([x[0] - half, x[0] + half])
        counts, edges = np.histogram(x, bins=edges)
        width = float(edges[1] - edges[0])
        ax.bar(edges[:-1], counts, width, align="edge", color=INSIDE, linewidth=0.4,
               edgecolor="white", label=f"{x.size} parts")
        reach = [float(edges[0]), float(edges[-1])] + [v for v in (lower, upper) if v is not None]
        sigma = max([s for s in (std, within) if s and s > 0], default=0.0)
        if sigma:
            reach += [mean - 3.5 * sigma, mean + 3.5 * sigma]
        low_x, high_x = min(reach), max(reach)
        pad = 0.05 * (high_x - low_x or 1.0)
        low_x, high_x = low_x - pad, high_x + pad
        ax.set_xlim(low_x, high_x)
        top = max(int(counts.max()), 1) * 1.25
        xs = [low_x + (high_x - low_x) * i / 300 for i in range(301)]
        scale = x.size * width
        for sigma_, style, label in ((std, "-", "overall"), (within, "--", "within")):
            ys = _normal_curve(xs, mean, sigma_ or 0.0, scale)
            if ys is not None:
                ax.plot(xs, ys, color=FIT, linewidth=1.1, linestyle=style, label=label)
                top = max(top, max(ys) * 1.15)
        if fit_density is not None:
            ys = [scale * float(y) for y in fit_density(np.asarray(xs))]
            if all(math.isfinite(y) for y in ys):
                ax.plot(xs, ys, color=ACCENT, linewidth=1.3, label=_label(fit_label or "fit"))
                top = max(top, max(ys) * 1.15)
        ax.set_ylim(0, top)
        for value, name, side in ((lower, "LSL", "left"), (upper, "USL", "right")):
            if value is None:
                continue
            ax.axvline(value, color=LIMIT, linewidth=1.3, linestyle="--")
            ax.annotate(f" {name} ", (value, top), xytext=(0, -2), textcoords="offset points",
                        ha=side, va="top", color=LIMIT, fontsize=7.5)
        if target is not None:
            ax.axvline(target, color="#2E7D32", linewidth=1.1, linestyle=":")
            ax.annotate(" target ", (target, top), xytext=(0, -2), textcoords="offset points",
                        ha="center", va="top", color="#2E7D32", fontsize=7.5)
        ax.set_xlabel(f"deviation from nominal [{unit}]")
        ax.set_ylabel("parts")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set_title("Capability histogram", loc="left")
        ax.grid(axis="x", visible=False)
        figure.legend(loc="outside lower center", ncols=4, fontsize=7, handlelength=1.6,
                      columnspacing=1.0)
        return _image(figure, dpi)


def probability_plot(values: Sequence[float], z: Sequence[float], line: Sequence[float],
                     band_z: Sequence[float], band_lower: Sequence[float],
                     band_upper: Sequence[float], confidence: float, unit: str,
                     note: str | None = None, *, dpi: int | None = None) -> str | bytes:
    """The normal probability plot of one row's parts (tolalloc.capability.probability_plot:
    the sorted values against their normal scores, the line of the overall mean and sigma,
    its pointwise confidence band), the y axis in percent; ``note`` (the Anderson-Darling A^2
    and p as the report shows them) in a corner."""
    from scipy.special import ndtri

    unit = _label(unit)
    with matplotlib.rc_context(_STYLE):
        figure = Figure(figsize=(CAPABILITY_HALF_WIDTH, 2.6), layout="constrained")
        ax = figure.add_subplot()
        ax.fill_betweenx(band_z, band_lower, band_upper, color=MUTED, alpha=0.45, linewidth=0,
                         label=f"{100 * confidence:g} % band")
        ax.plot(line, z, color=FIT, linewidth=1.1, label="normal, overall")
        ax.plot(values, z, linestyle="none", marker="o", markersize=3.2, color=INSIDE,
                label="parts")
        ticks = [(float(ndtri(t / 100)), t) for t in PROBABILITY_TICKS]
        low, high = min(z) - 0.25, max(z) + 0.25
        ax.set_ylim(low, high)
        ax.set_yticks([v for v, _ in ticks if low <= v <= high],
                      [f"{t:g}" for v, t in ticks if low <= v <= high])
        ax.set_ylabel("percent")
        ax.set_xlabel(f"deviation from nominal [{unit}]")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        if note:
            ax.text(0.03, 0.97, _label(note), transform=ax.transAxes,
                    ha="left", va="top", fontsize=7.5,
                    bbox={"facecolor": "white", "edgecolor": "#CCCCCC", "linewidth": 0.5,
                          "boxstyle": "round,pad=0.3"})
        ax.set_title("Normal probability plot", loc="left")
        figure.legend(loc="outside lower center", ncols=3, fontsize=7, handlelength=1.6,
                      columnspacing=1.0)
        return _image(figure, dpi)


def control_chart(values: Sequence[float], centre: float, lower: float, upper: float,
                  ranges: Sequence[float], range_centre: float, range_upper: float,
                  unit: str, *, dpi: int | None = None) -> str | bytes:
    """The I-MR chart of one row's parts in production order (tolalloc.capability.
    individuals_chart): the individuals with their centre and 3-sigma limits (sigma from the
    moving range) above, the moving ranges with their centre and upper limit below; a point
    beyond a limit in red."""
    unit = _label(unit)
    with matplotlib.rc_context(_STYLE):
        figure = Figure(figsize=(WIDTH, 2.6), layout="constrained")
        top, bottom = figure.subplots(2, 1, sharex=True)
        order = list(range(1, len(values) + 1))
        for ax, xs, ys, lines, title in (
                (top, order, values, ((centre, "-", f"x̄ {centre:.4g}"),
                                      (upper, "--", f"UCL {upper:.4g}"),
                                      (lower, "--", f"LCL {lower:.4g}")), "Individuals"),
                (bottom, order[1:], ranges, ((range_centre, "-", f"MR̄ {range_centre:.4g}"),
                                             (range_upper, "--", f"UCL {range_upper:.4g}")),
                 "Moving range")):
            ax.plot(xs, ys, color=INSIDE, linewidth=0.8, marker="o", markersize=2.4)
            high = [(x, y) for x, y in zip(xs, ys)
                    if y > lines[1][0] or (len(lines) > 2 and y < lines[2][0])]
            if high:
                ax.plot([x for x, _ in high], [y for _, y in high], linestyle="none",
                        marker="o", markersize=3.4, color=OUTSIDE)
            for value, style, text in lines:
                ax.axhline(value, color=LIMIT if style == "--" else FIT, linewidth=0.9,
                           linestyle=style)
                ax.annotate(text, (1.0, value), xycoords=("axes fraction", "data"),
                            xytext=(2, 0), textcoords="offset points", ha="left",
                            va="center", fontsize=6.5, color=LIMIT if style == "--" else FIT)
            ax.set_title(title, loc="left", fontsize=8.5)
            ax.grid(axis="x", visible=False)
        top.set_ylabel(f"[{unit}]")
        bottom.set_ylabel(f"[{unit}]")
        bottom.set_xlabel("part, in production order")
        bottom.xaxis.set_major_locator(MaxNLocator(8, integer=True))
        return _image(figure, dpi)
