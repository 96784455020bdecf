"""Numbers and tolerances as people type them, read the way a person reads them.

Text cells (a number typed into a text-formatted cell, a CSV field, a supplier's
``'0,015``) are read by these rules; whatever a rule had to assume is returned as a note so
the reader can say it:

* spaces of any width (no-break, thin, narrow), a leading apostrophe, the unicode minus and
  dashes (``−``, ``–``, fullwidth forms: NFKC) are what they look like;
* thousands separators: ``1,000,000``, ``1.234,5``, ``1 000``, ``1'000`` (Swiss);
* a decimal comma: ``0,015``, ``1,5``, ``-2,25`` (a group that is not three digits, or a
  leading zero, cannot be a thousands group);
* ``1,000`` or ``12,500`` (one comma, three digits after it) is ambiguous: an integer
  setting (samples, seed) takes it as thousands; a length or other number follows the
  workbook's own convention (:class:`Convention`: other cells that can only be decimal
  commas, or only thousands separators) and says so; with no evidence it is an error that
  asks for ``1000`` or ``1.0``;
* an exponent (``1e6``, ``1,5E-3``) and a trailing unit (``0.02 mm``, ``20 µm``, ``0.5"``)
  are read; the unit is returned for the caller to convert or check.

Tolerance text (a ``Tolerance`` column): ``±0.02``, ``+/-0.02``, ``+0.05/-0``, ``+0.05 -0.02``,
``-0.02/+0.05``, ``0.250 +/-0.005`` (a nominal with its tolerance), ``± 0,05``; the zero side
unsigned, as drawings write it (``0/-0.2``, ``+0.1/0``: zero has no sign, so nothing is
assumed); a percentage of the nominal (``±0.5%``, ``+1/-0.5 %``, ``20 ±0.5%``), returned as
fractions with ``relative`` set for the caller to multiply by the nominal
(:func:`of_nominal`). A side without its sign that is not zero (``-0.1/0.2``, ``0.1/0.2``) is
refused: it could sit on either side of the nominal.
"""
from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass, field

#: characters read as a minus sign: hyphen-minus, minus, figure/en/em dashes, small and
#: fullwidth hyphen-minus (after NFKC most fold to '-' or stay as dashes)
_MINUS = "\u2212\u2012\u2013\u2014\ufe63\uff0d"
_SPACES = "\u00a0\u202f\u2009\u2007\u2002\u2003\u2004\u2005\u2006\u2008\u200a"
_UNIT = r"[A-Za-zµμ\"'”″]+(?:/[A-Za-zµμ]+)?|%"
_NUMBER_WITH_UNIT = re.compile(
    rf"^(?P<number>[+-]?(?:\d[\d.,' ]*)?\d(?:[eE][+-]?\d+)?|[+-]?[.,]\d+(?:[eE][+-]?\d+)?)"
    rf"\s*(?P<unit>{_UNIT})?$")
_GROUPED = re.compile(r"^\d{1,3}(?:[,]\d{3})+$")
#: a number as Python writes it (ASCII digits, one decimal point, no separators or spaces)
_PLAIN = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]+)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")


class NotANumber(ValueError):
    """Raised with the reason and a hint when text cannot be read as a number."""


class _BadGrouping(NotANumber):
    """A space or apostrophe that does not separate groups of three digits."""


@dataclass
class Convention:
    """What the workbook's own unambiguous cells say about commas.

    decimal_comma : cells that can only be decimal commas (``0,015``, ``1,5``)
    thousands_comma : cells that can only be thousands separators (``1,000,000``, ``1,234.5``)
    source : what the cells are in, as the notes name it ('workbook', 'file')
    """

    decimal_comma: list[str] = field(default_factory=list)
    thousands_comma: list[str] = field(default_factory=list)
    source: str = "workbook"

    def observe(self, text: str, where: str) -> None:
        """Record what ``text`` (at ``where``) tells about the convention."""
        if text.isascii() and "," not in text:
            return  # only a comma tells (NFKC leaves ASCII as it is)
        try:
            number, _ = _split(clean(text))
        except NotANumber:
            return
        digits = number.lstrip("+-")
        if "," in digits and "." in digits:
            (self.thousands_comma if digits.rfind(".") > digits.rfind(",")
             else self.decimal_comma).append(where)
        elif digits.count(",") == 1:
            whole, _, fraction = digits.partition(",")
            if len(fraction) != 3 or whole in ("", "0"):
                self.decimal_comma.append(where)
        elif digits.count(",") > 1 and _GROUPED.match(digits):
            self.thousands_comma.append(where)

    @property
    def reading(self) -> str | None:
        """'decimal', 'thousands', or None when the cells say nothing or disagree."""
        if self.decimal_comma and not self.thousands_comma:
            return "decimal"
        if self.thousands_comma and not self.decimal_comma:
            return "thousands"
        return None


def clean(text: str) -> str:
    """NFKC, the spaces and minus signs people type, no leading apostrophe, stripped."""
    text = unicodedata.normalize("NFKC", str(text))
    for space in _SPACES:
        text = text.replace(space, " ")
    for minus in _MINUS:
        text = text.replace(minus, "-")
    text = text.strip()
    if text.startswith("'"):
        text = text[1:].strip()
    return re.sub(r"^([+-])\s+(?=[\d.,])", r"\1", text)


def _split(text: str) -> tuple[str, str | None]:
    match = _NUMBER_WITH_UNIT.match(text)
    if not match:
        raise NotANumber("not a number")
    number = match.group("number")
    # a space or an apostrophe only between groups of three digits (1 000, 12'345, 0.000 05):
    # '10 0.2' is two numbers, not 100.2
    if re.search(r"[ '](?!\d{3}(?:[^\d]|$))", number):
        raise _BadGrouping(number)
    return number.replace(" ", "").replace("'", ""), match.group("unit")


@dataclass(frozen=True)
class Number:
    """A number read from text: its value, the unit written after it, and any assumption."""

    value: float
    unit: str | None = None
    note: str | None = None


def parse_number(text: str, *, integer: bool = False, convention: Convention | None = None
                 ) -> Number:
    """Read a number typed as text (module docstring); NotANumber says why not."""
    if _PLAIN.match(text) and not ("." in text and convention is not None
                                   and convention.reading == "decimal"):
        return Number(float(text))  # what the rules below make of it, 10x faster
    cleaned = clean(text)
    if not cleaned:
        raise NotANumber("the cell is empty")
    try:
        number, unit = _split(cleaned)
    except _BadGrouping as error:
        raise NotANumber(f"the spaces or apostrophes in {text.strip()!r} do not separate "
                         "groups of three digits; write one number (10.2, 1 000)") from error
    except NotANumber:
        hint = ""
        if re.search(r"\d", cleaned) and re.search(r"[±]|\+/-", cleaned):
            hint = " (a tolerance such as ±0.02 belongs in a Tolerance column)"
        raise NotANumber("not a number" + hint) from None
    mantissa, exponent = re.match(r"^(.*?)([eE][+-]?\d+)?$", number).groups()
    sign = ""
    if mantissa[:1] in "+-":
        sign, mantissa = mantissa[:1], mantissa[1:]
    note = None
    if "," in mantissa and "." in mantissa:
        if mantissa.rfind(",") > mantissa.rfind("."):  # 1.234,5
            whole, fraction = mantissa.rsplit(",", 1)
            if not re.fullmatch(r"\d{1,3}(?:\.\d{3})*", whole):
                raise NotANumber(f"the separators in {text.strip()!r} do not form a number")
            mantissa = whole.replace(".", "") + "." + fraction
        else:  # 1,234.5
            whole, fraction = mantissa.rsplit(".", 1)
            if not _GROUPED.match(whole):
                raise NotANumber(f"the separators in {text.strip()!r} do not form a number")
            mantissa = whole.replace(",", "") + "." + fraction
    elif mantissa.count(",") > 1:
        if not _GROUPED.match(mantissa):
            raise NotANumber(f"the commas in {text.strip()!r} do not form a number")
        mantissa = mantissa.replace(",", "")
    elif mantissa.count(",") == 1:
        whole, fraction = mantissa.split(",")
        ambiguous = len(fraction) == 3 and whole not in ("", "0") and not exponent
        if not ambiguous:
            mantissa = f"{whole or '0'}.{fraction}"
        else:
            reading = "thousands" if integer else (convention.reading if convention else None)
            if reading is None:
                decimal = repr(float(f"{whole}.{fraction}"))
                raise NotANumber(
                    f"{text.strip()!r} could be {whole}{fraction} (thousands separator) or "
                    f"{decimal} (decimal comma); write {whole}{fraction} or {decimal}")
            if reading == "thousands":
                mantissa = whole + fraction
                why = ("an integer setting" if integer
                       else f"the {convention.source} writes thousands so")
            else:
                mantissa = f"{whole}.{fraction}"
                why = f"the {convention.source} writes decimal commas elsewhere"
            note = f"{text.strip()!r} read as {sign}{mantissa} ({why})"
    elif mantissa.count(".") > 1:
        if not re.fullmatch(r"\d{1,3}(?:\.\d{3})+", mantissa):
            raise NotANumber(f"the dots in {text.strip()!r} do not form a number")
        mantissa = mantissa.replace(".", "")
        note = f"{text.strip()!r} read as {sign}{mantissa} (dots as thousands separators)"
    elif "." in mantissa and convention is not None and convention.reading == "decimal":
        whole, fraction = mantissa.split(".")
        if len(fraction) == 3 and whole not in ("", "0") and not exponent:
            raise NotANumber(
                f"{text.strip()!r} could be {whole}{fraction} (the {convention.source} writes decimal "
                f"commas, so a dot may group thousands) or {float(mantissa)!r}; write "
                f"{whole}{fraction} or {float(mantissa)!r}")
    try:
        value = float(sign + mantissa + (exponent or ""))
    except ValueError:
        raise NotANumber("not a number") from None
    return Number(value, unit, note)


# --------------------------------------------------------------------------------------
# Tolerance text
# --------------------------------------------------------------------------------------

_UNSIGNED = r"(?:\d[\d.,]*|[.,]\d+)(?:[eE][+-]?\d+)?"
_NUM = rf"[+-]?{_UNSIGNED}"
_SYMMETRIC = re.compile(rf"^(?P<nominal>{_NUM})?\s*(?:±|\+\s*/\s*-|\+-)\s*(?P<tol>{_NUM})\s*"
                        rf"(?P<unit>{_UNIT})?$")
#: two deviations: both signed (``+0.05/-0.02``, ``+0.05 -0.02``), or, with a slash, one of
#: them unsigned (``0/-0.2``; :func:`parse_tolerance` refuses an unsigned side that is not 0)
_PAIR = re.compile(rf"^(?P<nominal>{_NUM}(?=\s+(?:[+-]|{_UNSIGNED}\s*/)))?\s*"
                   rf"(?P<a>[+-]?\s*{_UNSIGNED})\s*(?P<sep>/|\s)\s*(?P<b>[+-]?\s*{_UNSIGNED})\s*"
                   rf"(?P<unit>{_UNIT})?$")


@dataclass(frozen=True)
class Tolerance:
    """A tolerance read from text: deviations below and above nominal, the nominal if the
    text held one, the unit written, and what was assumed."""

    lower: float
    upper: float
    nominal: float | None = None
    unit: str | None = None
    note: str | None = None
    #: lower and upper are fractions of the nominal (the text gave a percentage)
    relative: bool = False


def of_nominal(fraction: float, nominal: float) -> float:
    """A deviation given as a share of the nominal (0.005 for 0.5 %): the share of the
    nominal's size, so ``-0.5 %`` of 20 and of -20 is -0.1."""
    return fraction * abs(nominal)


def _relative(tolerance: Tolerance) -> Tolerance:
    """A tolerance written with ``%``: its deviations as fractions of the nominal."""
    if tolerance.unit != "%":
        return tolerance
    return Tolerance(tolerance.lower / 100.0, tolerance.upper / 100.0, tolerance.nominal, None,
                     tolerance.note, relative=True)


def parse_tolerance(text: str, convention: Convention | None = None) -> Tolerance:
    """Read tolerance text (module docstring); NotANumber says why not."""
    cleaned = re.sub(r"\s+", " ", clean(text))

    def number(part: str) -> float:
        return parse_number(part.replace(" ", ""), convention=convention).value

    match = _SYMMETRIC.match(cleaned)
    if match:
        tol = abs(number(match.group("tol")))
        nominal = number(match.group("nominal")) if match.group("nominal") else None
        return _relative(Tolerance(-tol, tol, nominal, match.group("unit")))
    match = _PAIR.match(cleaned)
    unsigned = [side for side in ("a", "b") if match and match.group(side)[:1] not in "+-"]
    if match and unsigned and match.group("sep") != "/":
        match = None  # '10 0.2': two numbers, not a tolerance
    if match:
        for side in unsigned:
            if number(match.group(side)) != 0:
                written = match.group(side)
                raise NotANumber(
                    f"not a tolerance: {written!r} has no sign, so it could lie above or below "
                    f"the nominal; write +{written} or -{written} (only a zero side may go "
                    "without its sign, as in 0/-0.2)")
        first, second = sorted((number(match.group("a")) + 0.0, number(match.group("b")) + 0.0))
        nominal = number(match.group("nominal")) if match.group("nominal") else None
        return _relative(Tolerance(first, second, nominal, match.group("unit")))
    try:
        bare = parse_number(cleaned, convention=convention)
    except NotANumber:
        raise NotANumber("not a tolerance; write it as ±0.02, +0.05/-0.02, 0/-0.2 or "
                         "10 +/-0.1") from None
    tol = abs(bare.value)
    shown = f"{tol:g}{'%' if bare.unit == '%' else ''}"
    if cleaned[:1] in "+-" and tol != 0:
        sign = cleaned[0]
        raise NotANumber(f"not a tolerance: its sign says it is one side of a band, above or "
                         f"below the nominal, and a bare number is read as ±; write "
                         f"{sign}{shown}/0 for one side or ±{shown} for both")
    return _relative(Tolerance(
        -tol, tol, None, bare.unit,
        f"{text.strip()!r} read as ±{shown} (a bare number in a tolerance column is taken as a "
        "symmetric tolerance; write +0.05/-0 for one-sided)"))
