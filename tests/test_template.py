"""Templates and samples: generated from the schema, shipped files kept in sync."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import openpyxl
from openpyxl.utils import get_column_letter
import pytest

from tolalloc.reader import read_workbook
from tolalloc.schema import COLUMNS, CONTRIBUTORS_SHEET, SETTINGS_SHEET
from tolalloc.template import INPUT_ROWS, build_workbook, template_name, write_template
from tolalloc.xlsxio import save_workbook

ROOT = Path(__file__).resolve().parents[1]


def content(path: Path) -> dict:
    """Everything a user sees in a workbook: values, fills, validations, comments, widths,
    and how it prints."""
    wb = openpyxl.load_workbook(path)
    result = {}
    for ws in wb.worksheets:
        cells = {c.coordinate: (c.value, c.fill.fgColor.rgb, c.font.b,
                                c.comment.text if c.comment else None)
                 for row in ws.iter_rows() for c in row if c.value is not None or c.has_style}
        validations = sorted((str(v.sqref), v.formula1) for v in ws.data_validations.dataValidation)
        widths = {k: d.width for k, d in ws.column_dimensions.items()}
        result[ws.title] = (cells, validations, widths, ws.freeze_panes, printing(ws))
    return result


def printing(ws) -> tuple:
    """How a sheet prints: area, repeated rows, orientation, pages wide and tall."""
    return (ws.print_area, ws.print_title_rows, ws.page_setup.orientation,
            ws.sheet_properties.pageSetUpPr.fitToPage if ws.sheet_properties.pageSetUpPr else None,
            ws.page_setup.fitToWidth, ws.page_setup.fitToHeight)


MODELS = ["rv-reducer", "linear", "formula"]


@pytest.mark.parametrize("model", MODELS)
def test_templates_print_one_page_wide_with_their_headers(model):
    """Every template sheet prints landscape, one page wide, over its whole table (the
    Contributors' prepared input rows), with the header row on every page."""
    wb = openpyxl.load_workbook(ROOT / "templates" / template_name(model))
    for ws in wb.worksheets:
        area, titles, orientation, fit, wide, tall = printing(ws)
        assert (orientation, fit, wide, tall) == ("landscape", True, 1, 0), ws.title
        last = f"{openpyxl.utils.get_column_letter(ws.max_column)}${ws.max_row}"
        assert area == f"'{ws.title}'!$A$1:${last}", ws.title
        assert titles == (None if ws.title in ("Instructions", "Model") else "$1:$1"), ws.title
    assert wb[CONTRIBUTORS_SHEET].max_row == INPUT_ROWS + 1


@pytest.mark.parametrize("model", MODELS)
def test_shipped_templates_match_the_generator(tmp_path, model):
    fresh = tmp_path / template_name(model)
    write_template(model, fresh)
    assert content(ROOT / "templates" / template_name(model)) == content(fresh), (
        f"templates/ is out of date: run `tolalloc new {model} templates/{template_name(model)} "
        "--force`")


def test_shipped_sample_matches_its_builder(tmp_path):
    # the builder writes beside itself; run a copy in tmp_path
    copy = tmp_path / "build_samples.py"
    copy.write_text((ROOT / "samples" / "build_samples.py").read_text().replace(
        "sys.path.insert(0, str(HERE.parent))", f"sys.path.insert(0, {str(ROOT)!r})"))
    subprocess.run([sys.executable, str(copy)], check=True, capture_output=True)
    for name in ("RV-40E-121.xlsx", "motor-assembly-gap.xlsx", "pin-in-bore.xlsx",
                 "gearbox-end-play-and-seal-gap.xlsx", "pin-in-bore-two-gaps.xlsx",
                 "RV-40E-121-stages.xlsx"):
        assert content(ROOT / "samples" / name) == content(tmp_path / name), (
            f"samples/{name} is out of date: run `python samples/build_samples.py`")


@pytest.mark.parametrize("model", MODELS)
def test_template_headers_are_the_schema(model):
    wb = openpyxl.load_workbook(ROOT / "templates" / template_name(model))
    assert [c.value for c in wb[CONTRIBUTORS_SHEET][1]] == [c.header for c in COLUMNS]
    assert [c.value for c in wb[SETTINGS_SHEET][1]] == ["Key", "Value", "Unit", "Note"]
    validated = {str(v.sqref).split(":")[0] for v in wb[CONTRIBUTORS_SHEET].data_validations.dataValidation}
    # dropdowns for Stage (rv only), Unit, Distribution, Locked, Cost model
    letters = {c.header: get_column_letter(j) for j, c in enumerate(COLUMNS, start=1)}
    expected = {f"{letters[h]}2" for h in ("Unit", "Distribution", "Locked", "Cost model")} \
        | ({f"{letters['Stage']}2"} if model == "rv-reducer" else set())
    assert validated == expected
    settings = wb[SETTINGS_SHEET]
    model_row = next(r for r in settings.iter_rows(min_row=2) if r[0].value == "model")
    assert model_row[1].value == model
    assert any(str(v.sqref) == model_row[1].coordinate and "rv-reducer" in v.formula1
               for v in settings.data_validations.dataValidation)


def test_filled_template_reads(tmp_path):
    """The blank RV template plus geometry and bands is a valid workbook."""
    wb = openpyxl.load_workbook(ROOT / "templates" / "rv-reducer.xlsx")
    settings = wb[SETTINGS_SHEET]
    values = dict(pin_circle_radius=64, pin_radius=3, eccentricity=1.3, cycloid_teeth=39,
                  sun_teeth=12, planet_teeth=36, module=1.5)
    for row in settings.iter_rows(min_row=2):
        if row[0].value in values:
            row[1].value = values[row[0].value]
    ws = wb[CONTRIBUTORS_SHEET]
    for r in range(2, ws.max_row + 1):
        if ws.cell(r, 1).value:
            ws.cell(r, 5).value, ws.cell(r, 6).value = 0.0, 0.001
    path = tmp_path / "filled.xlsx"
    wb.save(path)
    project = read_workbook(path)
    assert len(project.contributors) == 16
    assert project.settings.geometry["eccentricity"] == 1.3


def test_schema_choices_match_the_modules_that_use_them():
    """The schema is the one source for the sheets; the modules must accept what it offers."""
    from tolalloc import allocation, distributions, schema

    assert schema.METHODS == ("none",) + allocation.METHODS
    assert schema.CRITERIA == allocation.CRITERIA
    assert schema.COST_MODELS == allocation.COST_MODELS
    assert distributions.DISTRIBUTIONS == tuple(
        next(c for c in schema.COLUMNS if c.header == "Distribution").choices)


def test_templates_and_samples_are_not_marked_as_outputs():
    """A filled template must never be taken for a results file a run may replace."""
    from tolalloc.files import is_tolalloc_output

    # results a run wrote beside a sample (the README's first command does) are outputs
    samples = [p for p in (ROOT / "samples").rglob("*.xlsx") if ".results." not in p.name]
    for path in [*(ROOT / "templates").glob("*.xlsx"), *samples]:
        assert not is_tolalloc_output(path), path


def test_formula_template_cached_values_are_libreoffices(tmp_path):
    """The formula template's Model sheet carries the nominal values of its formulas as
    cached results: LibreOffice's own recalculation gives the same (Model!B7 is the
    output, 0 at the nominal: bore and pin both 20 mm, no offset)."""
    from libreoffice import recalculated_values, soffice_available

    if not soffice_available():
        pytest.skip("LibreOffice (soffice) is not installed")
    from tolalloc.xlsxio import read_cached_values

    path = ROOT / "templates" / "formula.xlsx"
    cached = {k: v for k, v in read_cached_values(path).items() if k[0] == "Model"}
    assert set(cached) == {("Model", c) for c in ("B3", "B4", "B5", "B7")}
    recalculated = recalculated_values(path, tmp_path / "lo")
    for key, value in cached.items():
        assert recalculated[key] == pytest.approx(value, abs=1e-12), key
    assert cached[("Model", "B7")] == 0.0
