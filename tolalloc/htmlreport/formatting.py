"""Numbers as the report shows them: the rounding rules of the results workbook.

Each function is the text form of one workbook number format (tolalloc.sheets,
tolalloc.writer), so a number reads the same in the report as in the Summary sheet:

* output quantities [output unit]: ``0.0000`` (:func:`tolalloc.formatting.fixed`, no ``-0.0000``);
* yields, intervals and tail shares: percent with enough decimals that a share near 0 or 1
  never shows as 0 % or 100 % (:func:`tolalloc.formatting.percent`, at least 4 decimals);
* variance and worst-case shares: ``0.0%``; width change ``+0.0%``;
* Cp / Cpk, sensitivities, cost: ``0.000``; sigma of a row [mm]: ``0.00000``;
* band ends in a row's unit: ``0.000`` for um, ``0.0000`` for mm (writer.common.band_format);
* sample counts ``#,##0``; ppm ``0``, with more decimals for a non-zero value that would
  round to 0 (the rule of tolalloc.formatting.percent: never a silent 0); a rare-event
  probability in ppm to 3 significant digits (the run summary's).

:class:`Number` carries the value with its text and the document key it came from, for the
``data-key`` / ``data-value`` attributes the tests (and other tools) read.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .. import formatting

DASH = "\u2014"  # shown for a value the source does not have


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def fixed(value, decimals: int = 4) -> str:
    """``0.0000`` (decimals 4): an output quantity; never ``-0.0000``."""
    if not _finite(value):
        return _infinite(value)
    return formatting.fixed(value, decimals)


def _infinite(value) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isinf(value):
        return "\u221e" if value > 0 else "\u2212\u221e"
    return DASH


def share(value) -> str:
    """A yield or a tail share: ``99.8280 %``, ``0.0083 %``; never 0 % or 100 % for a value
    that is not exactly 0 or 1 (:func:`tolalloc.formatting.percent`, as the workbook shows it)."""
    if not _finite(value):
        return DASH
    return formatting.percent(value, " ")


def percent1(value) -> str:
    """A variance or worst-case share, ``0.0%``."""
    if not _finite(value):
        return DASH
    return f"{round(100 * value, 1) + 0.0:.1f} %"


def change(value) -> str:
    """A width change, ``+0.0%;-0.0%;0.0%``."""
    if not _finite(value):
        return DASH
    rounded = round(100 * value, 1) + 0.0
    return "0.0 %" if rounded == 0 else f"{rounded:+.1f} %"


def points(value) -> str:
    """A difference of two yields in percentage points, to the yields' own 4 decimals and
    without a % sign (``+0.0100``: 99.9900 % less 99.9800 %); ``0.0000`` for none."""
    if not _finite(value):
        return DASH
    rounded = round(100 * value, formatting.PERCENT_DECIMALS) + 0.0
    return f"{rounded:.{formatting.PERCENT_DECIMALS}f}" if rounded == 0 else \
        f"{rounded:+.{formatting.PERCENT_DECIMALS}f}"


def ppm(value) -> str:
    """Parts per million, ``0``, with decimals added until a non-zero value is not shown as 0."""
    if not _finite(value):
        return DASH
    if value == 0:
        return "0"
    decimals = 0
    while decimals < 6 and round(value, decimals) == 0:
        decimals += 1
    return f"{value:,.{decimals}f}"


def ppm3(value) -> str:
    """Parts per million to 3 significant digits, as the run summary gives a rare-event
    probability (tolalloc.report: ``0.287 ppm``), never in exponent notation."""
    if not _finite(value):
        return DASH
    if value == 0:
        return "0"
    decimals = min(12, max(0, 2 - math.floor(math.log10(abs(value)))))
    return f"{value:,.{decimals}f}"


def count(value) -> str:
    """``#,##0``."""
    if not _finite(value):
        return DASH
    return f"{round(value):,d}"


def band(value, row_unit: str | None) -> str:
    """A band end in its row's unit: ``0.000`` um, ``0.0000`` mm (writer.common.band_format)."""
    if not _finite(value):
        return DASH
    return fixed(value, 3 if row_unit in ("um", "µm", "μm", "micron") else 4)


def integer(value) -> str:
    """A whole number as it is, without grouping (a seed: it is copied, not read)."""
    if not _finite(value):
        return DASH
    return str(int(value))


def plain(value) -> str:
    """Text as it is; a number with up to 6 significant digits; None as a dash."""
    if value is None or value == "":
        return DASH
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else _infinite(value)
    return str(value)


#: the characters of a text shown in the report (a sentence, a name) and of an ID or a label
#: in a table or figure; longer text is cut there (:func:`shown`), the JSON keeps all of it
TEXT_CHARACTERS = 2000
LABEL_CHARACTERS = 80


def shown(text, limit: int = TEXT_CHARACTERS) -> str:
    """``text`` for display: cut to ``limit`` characters, the last one an ellipsis, when it is
    longer (a 100,000-character ID from a file would stall the PDF renderer and the page)."""
    text = str(text)
    return text if len(text) <= limit else text[:limit - 1] + "\u2026"


FORMATS = {"fixed": fixed, "share": share, "percent1": percent1, "change": change,
           "points": points, "ppm": ppm,
           "ppm3": ppm3,
           "count": count, "plain": plain, "integer": integer,
           "fixed3": lambda v: fixed(v, 3), "fixed5": lambda v: fixed(v, 5),
           "fixed6": lambda v: fixed(v, 6)}


@dataclass(frozen=True)
class Number:
    """A number as shown: ``value`` (None when absent), its ``text``, the document ``key`` it
    was read from (dotted path, e.g. ``monte_carlo.yield_ci95.0``; None for a derived value),
    ``derived``: the report computed it from document values (normal tails, say), and
    ``factor``: the text shows ``value * factor`` (a band end in its row's unit)."""

    value: float | int | None
    text: str
    key: str | None = None
    derived: bool = False
    factor: float = 1.0  # the text shows value x factor (a band in um: 1000 per mm)

    @property
    def present(self) -> bool:
        return self.value is not None


def number(value, style: str = "fixed", key: str | None = None, derived: bool = False) -> Number:
    """``value`` formatted by the rule ``style`` (:data:`FORMATS`)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        value = None
    return Number(value, FORMATS[style](value), key if value is not None else None, derived)
