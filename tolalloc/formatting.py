"""How a share and an output quantity read in every output: one rule for each.

A share (a yield, a tail fraction, a target) is shown as a percentage with
``PERCENT_DECIMALS`` decimals, more where fewer would round a share near 0 or 1 onto
0 % or 100 % (a yield of 0.999996 reads 99.9996 %, not 100.0000 %), and none for exactly
0 or 1. The run summary, the verdicts, the JSON reasons, the results workbook's number
formats and the HTML report all take their digits from :func:`percent_decimals`.

An output quantity [output unit] is shown with four decimals, never as ``-0.0000``. A
percentile of an output is named by :func:`percentile_key` (``'99.865'``) in every result.
A document becomes strict JSON through :func:`json_safe`; a time reads as :func:`duration`.
"""
from __future__ import annotations

import math

#: decimals of a share shown as a percentage (99.7300 %), unless more are needed
PERCENT_DECIMALS = 4
#: the percentiles [%] of an output that the Monte Carlo and the exact method report: the
#: +-3 sigma points (0.135, 99.865), 1, 50, 99
PERCENTILES = (0.135, 1.0, 50.0, 99.0, 99.865)
#: the most decimals a share is given (a share within 1e-12 of 0 or 1 rounds onto it)
MOST_PERCENT_DECIMALS = 10


def percent_decimals(share: float) -> int:
    """The decimals of ``share`` as a percentage: 0 for exactly 0 or 1, else
    ``PERCENT_DECIMALS``, more until it does not round onto 0 % or 100 %."""
    if share in (0.0, 1.0):
        return 0
    digits = PERCENT_DECIMALS
    while digits < MOST_PERCENT_DECIMALS and round(share * 100, digits) in (0.0, 100.0):
        digits += 1
    return digits


def percent(share: float, space: str = "") -> str:
    """``share`` as text, ``69.2650%`` (``space=" "``: ``69.2650 %``)."""
    return f"{share * 100:.{percent_decimals(share)}f}{space}%"


def ppm(share: float) -> str:
    """A failure probability as text in parts per million, ``0.287 ppm``, ``17.1 ppm``."""
    return f"{share * 1e6:.3g} ppm"


def percent_to(share: float, step: float | None) -> str:
    """``share`` as a percentage to the digit ``step`` (a share: 0.001 shows 74.5%), the
    digit an interval's end is stable to; as :func:`percent` without a step, with a step that
    is not a share above 0 (a document read back may hold any number), or where the step
    would round a share near 0 or 1 onto 0 % or 100 %."""
    if step is None or not 0 < step <= 1:
        return percent(share)
    digits = max(0, -math.floor(math.log10(step * 100) + 1e-9))
    text = f"{share * 100:.{digits}f}"
    if share not in (0.0, 1.0) and float(text) in (0.0, 100.0):
        return percent(share)
    return f"{text}%"


def contribution(share: float) -> str:
    """A contributor's share of the output (variance share) where rows are listed by it:
    whole percent, one decimal below 0.5 %, never a listed row at 0 % (``<0.1%``)."""
    for shown in (f"{share:.0%}", f"{share:.1%}"):
        if shown not in ("0%", "0.0%"):
            return shown
    return "<0.1%"


def percent_format(share) -> str:
    """The spreadsheet number format that shows ``share`` as :func:`percent` does
    (``0.0000%``; a non-number, a formula's cell say, gets ``PERCENT_DECIMALS``)."""
    digits = (percent_decimals(share) if isinstance(share, (int, float))
              and not isinstance(share, bool) else PERCENT_DECIMALS)
    return "0." + "0" * digits + "%" if digits else "0%"


def fixed(value: float, decimals: int = 4) -> str:
    """An output quantity with ``decimals`` decimals, without a ``-0.0000`` for a value that
    rounds to zero."""
    return f"{round(value, decimals) + 0.0:.{decimals}f}"


def duration(seconds: float) -> str:
    """A time for people: ``0.012 s``, ``42 s``, ``12 min``, ``5.1 h``, ``1,157 days``."""
    if seconds < 10:
        return f"{seconds:.2g} s"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:,.0f} days"


def percentile_key(p: float) -> str:
    """The key of the percentile ``p`` [%] in a result: ``'0.135'``, ``'50'``."""
    return f"{p:g}"


def json_safe(value):
    """``value`` as strict JSON: numpy scalars to Python numbers, nan and inf to None,
    recursively through dicts, lists and tuples."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
