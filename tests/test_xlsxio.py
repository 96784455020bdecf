"""Tests of tolalloc.xlsxio on real files: cached values, LibreOffice recalculation, safe saving,
carried-over user values, round trips and loss detection."""
from __future__ import annotations

import copy
import hashlib
import re
import struct
import zipfile
import zlib
from pathlib import Path

import openpyxl
import pandas as pd
import pytest
from openpyxl.chart import BarChart, Reference
from openpyxl.comments import Comment
from openpyxl.styles import Font, PatternFill
from openpyxl.workbook.defined_name import DefinedName
from openpyxl.worksheet.datavalidation import DataValidation

from conftest import SHAPE_ANCHOR
from libreoffice import recalculated_values, soffice_available
from tolalloc import files, xlsxio
from tolalloc.errors import OutputError, WorkbookError

needs_soffice = pytest.mark.skipif(not soffice_available(),
                                   reason="LibreOffice (soffice) is not installed; "
                                          "apt-get install libreoffice-calc-nogui")

try:
    import PIL  # noqa: F401
    HAVE_PILLOW = True
except ImportError:
    HAVE_PILLOW = False


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def patch_zip(path: Path, changes: dict) -> None:
    """Rewrite the package at ``path``: ``changes`` maps a member to new bytes or to a function
    of its old bytes; new members are appended."""
    with zipfile.ZipFile(path) as source:
        members = {info.filename: source.read(info.filename) for info in source.infolist()}
    for name, change in changes.items():
        members[name] = change(members[name]) if callable(change) else change
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as target:
        for name, data in members.items():
            target.writestr(name, data)


def member(path: Path, name: str) -> str:
    with zipfile.ZipFile(path) as archive:
        return archive.read(name).decode("utf-8")


def tiny_png() -> bytes:
    """A valid 2x2 red RGB PNG built by hand (PNG specification, chunks IHDR/IDAT/IEND)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    raw = b"".join(b"\x00" + b"\xff\x00\x00" * 2 for _ in range(2))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


# --------------------------------------------------------------------------------------------
# output paths
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, expected", [
    ("IN.xlsx", "IN.results.xlsx"),
    ("IN.xlsm", "IN.results.xlsm"),       # macros stay possible
    ("IN.XLSX", "IN.results.xlsx"),
    ("IN.xltx", "IN.results.xlsx"),       # a template gives a workbook
    ("IN.xltm", "IN.results.xlsm"),
    ("IN.results.xlsx", "IN.results.xlsx"),  # re-running on an output replaces it
    ("my.book.v2.xlsx", "my.book.v2.results.xlsx"),
])
def test_default_output_path(tmp_path, name, expected):
    assert xlsxio.default_output_path(tmp_path / name) == tmp_path / expected


def plain_book(path: Path) -> Path:
    workbook = openpyxl.Workbook()
    workbook.active["A1"] = 1
    workbook.save(path)
    return path


def test_check_output_path_refuses_the_input(tmp_path):
    source = plain_book(tmp_path / "in.xlsx")
    with pytest.raises(OutputError, match="is the input workbook.*--in-place"):
        xlsxio.check_output_path(source, input_path=source, overwrite=True)
    # the same file through another spelling of the path
    with pytest.raises(OutputError, match="is the input"):
        xlsxio.check_output_path(tmp_path / "." / "in.xlsx", input_path=source)
    assert xlsxio.check_output_path(source, input_path=source, in_place=True) == source
    with pytest.raises(OutputError, match="In-place mode"):
        xlsxio.check_output_path(tmp_path / "other.xlsx", input_path=source, in_place=True)


def test_check_output_path_protects_foreign_files(tmp_path):
    source = plain_book(tmp_path / "in.xlsx")
    foreign = plain_book(tmp_path / "theirs.xlsx")
    with pytest.raises(OutputError, match="is not an output tolalloc wrote .*; pass --force .* or -o"):
        xlsxio.check_output_path(foreign, input_path=source)
    assert xlsxio.check_output_path(foreign, input_path=source, overwrite=True) == foreign
    text = tmp_path / "notes.xlsx"
    text.write_text("not a workbook")
    with pytest.raises(OutputError, match="is not an output tolalloc wrote"):
        xlsxio.check_output_path(text, input_path=source)
    # a file tolalloc wrote may be replaced without --force
    ours = tmp_path / "ours.xlsx"
    xlsxio.save_workbook(openpyxl.load_workbook(source), ours)
    assert files.is_tolalloc_output(ours) and not files.is_tolalloc_output(foreign)
    assert xlsxio.check_output_path(ours, input_path=source) == ours
    # ... unless a spreadsheet application has it open
    (tmp_path / ".~lock.ours.xlsx#").write_text("lock")
    with pytest.raises(OutputError, match="open in a spreadsheet application"):
        xlsxio.check_output_path(ours, input_path=source)


def test_check_output_path_bad_targets(tmp_path):
    source = plain_book(tmp_path / "in.xlsx")
    with pytest.raises(OutputError, match=r"must end in \.xlsx"):
        xlsxio.check_output_path(tmp_path / "out.csv", input_path=source)
    with pytest.raises(OutputError, match="does not exist"):
        xlsxio.check_output_path(tmp_path / "missing" / "out.xlsx", input_path=source)
    with pytest.raises(OutputError, match="has no macros"):
        xlsxio.check_output_path(tmp_path / "out.xlsm", input_path=source)
    (tmp_path / "dir.xlsx").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        xlsxio.check_output_path(tmp_path / "dir.xlsx", input_path=source)
    assert xlsxio.check_output_path(tmp_path / "new.xlsx", input_path=source) == tmp_path / "new.xlsx"


# --------------------------------------------------------------------------------------------
# cached values of the tool's formulas
# --------------------------------------------------------------------------------------------

def formula_book() -> tuple[openpyxl.Workbook, dict]:
    """Formulas of the kinds the writer uses, with their values computed by hand."""
    workbook = openpyxl.Workbook()
    data = workbook.active
    data.title = "Allocation"
    sensitivities = [1.5, -2.0, 0.25]
    bands = [0.010, 0.004, 0.120]
    data.append(["sensitivity", "band"])
    for s, b in zip(sensitivities, bands):
        data.append([s, b])
    data["D1"] = "=SUMPRODUCT(ABS(A2:A4),B2:B4)"
    data["D2"] = "=SQRT(SUMPRODUCT(A2:A4^2,B2:B4^2))"
    data["D3"] = "=SUM(B2:B4)"
    data["D4"] = '="worst case "&TEXT(D1,"0.000")'
    data["D5"] = "=D1>0.05"
    data["D6"] = "=1/0"
    summary = workbook.create_sheet("Summary Sheet")
    summary["A1"] = "='Allocation'!D1*2"
    worst = sum(abs(s) * b for s, b in zip(sensitivities, bands))  # 0.015 + 0.008 + 0.030
    rss = sum((s * b) ** 2 for s, b in zip(sensitivities, bands)) ** 0.5
    expected = {
        ("Allocation", "D1"): worst,
        ("Allocation", "D2"): rss,
        ("Allocation", "D3"): sum(bands),
        ("Allocation", "D4"): f"worst case {worst:.3f}",
        ("Allocation", "D5"): worst > 0.05,
        ("Allocation", "D6"): xlsxio.ExcelError("#DIV/0!"),
        ("Summary Sheet", "A1"): 2 * worst,
    }
    assert worst == pytest.approx(0.053)  # hand sum above
    return workbook, expected


def test_cached_values_are_seen_by_non_recalculating_readers(tmp_path):
    workbook, expected = formula_book()
    target = tmp_path / "out.xlsx"
    xlsxio.save_workbook(workbook, target, cached_values=expected)

    values = openpyxl.load_workbook(target, data_only=True)
    for (sheet, coordinate), value in expected.items():
        assert values[sheet][coordinate].value == value, (sheet, coordinate)
    formulas = openpyxl.load_workbook(target)
    assert formulas["Allocation"]["D1"].value == "=SUMPRODUCT(ABS(A2:A4),B2:B4)"

    frame = pd.read_excel(target, engine="openpyxl", sheet_name="Allocation", header=None)
    assert frame.iloc[0, 3] == pytest.approx(expected[("Allocation", "D1")])
    assert frame.iloc[3, 3] == "worst case 0.053"
    assert pd.read_excel(target, engine="openpyxl", sheet_name="Summary Sheet", header=None).iloc[0, 0] == \
        pytest.approx(0.106)

    sheet_xml = member(target, "xl/worksheets/sheet1.xml")
    assert re.search(r'<c r="D4" t="str"><f>[^<]*</f><v>worst case 0.053</v></c>', sheet_xml)
    assert re.search(r'<c r="D5" t="b"><f>[^<]*</f><v>1</v></c>', sheet_xml)
    assert re.search(r'<c r="D6" t="e"><f>1/0</f><v>#DIV/0!</v></c>', sheet_xml)
    assert re.search(r'<calcPr[^>]*fullCalcOnLoad="1"', member(target, "xl/workbook.xml"))
    assert files.MARKER_PROPERTY in member(target, "docProps/custom.xml")
    # read back through the module's own XML reader too
    assert xlsxio.read_cached_values(target) == expected


def test_recalc_on_load_can_be_switched_off(tmp_path):
    workbook, _ = formula_book()
    xlsxio.save_workbook(workbook, tmp_path / "out.xlsx", recalc_on_load=False)
    assert re.search(r'<calcPr[^>]*fullCalcOnLoad="0"', member(tmp_path / "out.xlsx", "xl/workbook.xml"))


def test_cached_values_must_name_formula_cells(tmp_path):
    workbook, expected = formula_book()
    with pytest.raises(ValueError, match="hold no formula: A2"):
        xlsxio.save_workbook(workbook, tmp_path / "out.xlsx", cached_values={("Allocation", "A2"): 1.0})
    with pytest.raises(ValueError, match="not in the workbook"):
        xlsxio.save_workbook(workbook, tmp_path / "out.xlsx", cached_values={("Nope", "A1"): 1.0})
    with pytest.raises(ValueError, match="cannot store"):
        xlsxio.save_workbook(workbook, tmp_path / "out.xlsx",
                             cached_values={("Allocation", "D1"): float("nan")})
    assert list(tmp_path.iterdir()) == []  # nothing written, no temporary file left


@needs_soffice
def test_cached_values_equal_libreoffice_recalculation(tmp_path):
    workbook, expected = formula_book()
    # control: a deliberately wrong cached value; only a real recalculation replaces it by 6
    workbook["Allocation"]["F1"] = "=1+2+3"
    cached = dict(expected)
    cached[("Allocation", "F1")] = 999
    target = tmp_path / "out.xlsx"
    xlsxio.save_workbook(workbook, target, cached_values=cached)

    recalculated = recalculated_values(target, tmp_path / "lo")
    assert recalculated[("Allocation", "F1")] == 6, "LibreOffice did not recalculate on load"
    for key, value in expected.items():
        if isinstance(value, float):
            assert recalculated[key] == pytest.approx(value, rel=1e-12), key
        else:
            assert recalculated[key] == value, key


# --------------------------------------------------------------------------------------------
# the user's own cached values
# --------------------------------------------------------------------------------------------

def user_formula_book(path: Path) -> Path:
    workbook = openpyxl.Workbook()
    sheet = workbook.active
    sheet.title = "Contributors"
    for i in range(1, 6):
        sheet.append([i, i * 0.5, f"=A{i}*B{i}"])
    sheet["D1"] = "=SUM(C1:C5)"
    sheet["D2"] = '=IF(D1>20,"large","small")'
    other = workbook.create_sheet("Checks")
    other["A1"] = "=Contributors!D1/5"
    workbook.save(path)
    return path


@needs_soffice
def test_user_cached_values_survive_load_and_save(tmp_path):
    # LibreOffice computes and stores the user's cached values, as Excel would on saving
    source = user_formula_book(tmp_path / "draft.xlsx")
    from libreoffice import recalculate
    user_file = recalculate(source, tmp_path / "user")
    cached = xlsxio.read_cached_values(user_file)
    # sum of i * i/2 for i = 1..5 = 55/2
    assert cached[("Contributors", "D1")] == pytest.approx(27.5)
    assert cached[("Contributors", "D2")] == "large"
    assert cached[("Checks", "A1")] == pytest.approx(5.5)

    loaded = xlsxio.load_for_update(user_file)
    assert openpyxl.load_workbook(user_file, data_only=False)["Contributors"]["C3"].value == "=A3*B3"
    target = tmp_path / "user.results.xlsx"
    xlsxio.save_workbook(loaded.workbook, target, cached_values=loaded.carried_cached_values())
    after = openpyxl.load_workbook(target, data_only=True)
    for (sheet, coordinate), value in cached.items():
        assert after[sheet][coordinate].value == value, (sheet, coordinate)
    assert after["Contributors"]["C5"].value == pytest.approx(12.5)  # 5 * 2.5


def test_carried_values_drop_cells_the_writer_changed(tmp_path):
    source = user_formula_book(tmp_path / "draft.xlsx")
    # give every formula a known cached value by editing the XML (no spreadsheet needed)
    patch_zip(source, {"xl/worksheets/sheet1.xml":
                       lambda xml: re.sub(rb"(<f>[^<]*</f>)<v\s*/>", rb"\1<v>7</v>", xml)})
    loaded = xlsxio.load_for_update(source)
    assert loaded.cached_values[("Contributors", "D1")] == 7
    loaded.workbook["Contributors"]["D1"] = "=SUM(C1:C4)"   # changed formula
    loaded.workbook["Contributors"]["C1"] = 3.0             # formula replaced by a number
    carried = loaded.carried_cached_values()
    assert ("Contributors", "D1") not in carried and ("Contributors", "C1") not in carried
    assert carried[("Contributors", "C2")] == 7
    xlsxio.save_workbook(loaded.workbook, tmp_path / "out.xlsx", cached_values=carried)


def test_read_cached_values_of_other_writers(tmp_path):
    """Shared formulas, shared-string and boolean results and cells without ``r`` (ECMA-376
    18.3.1.4, 18.3.1.40: ``r`` is optional) as other applications write them."""
    source = plain_book(tmp_path / "in.xlsx")
    sheet_data = (
        '<sheetData><row r="1"><c r="A1"><v>1</v></c>'
        '<c r="B1"><f t="shared" ref="B1:B2" si="0">A1*2</f><v>2</v></c></row>'
        '<row r="2"><c r="A2"><v>5</v></c><c r="B2"><f t="shared" si="0"/><v>10</v></c>'
        '<c t="s"><f>"x"</f><v>0</v></c><c t="b"><f>TRUE()</f><v>1</v></c>'
        '<c r="E2" t="str"><f>""</f><v></v></c><c r="F2"><f>A1</f></c></row></sheetData>')
    patch_zip(source, {
        "xl/worksheets/sheet1.xml": lambda xml: re.sub(rb"<sheetData>.*</sheetData>",
                                                       sheet_data.encode(), xml),
        "xl/sharedStrings.xml": b'<sst xmlns="http://schemas.openxmlformats.org/spreadsheetml/2006/main">'
                                b'<si><r><t>x</t></r><rPh><t>ignored</t></rPh></si></sst>',
    })
    assert xlsxio.read_cached_values(source) == {
        ("Sheet", "B1"): 2, ("Sheet", "B2"): 10, ("Sheet", "C2"): "x", ("Sheet", "D2"): True,
        ("Sheet", "E2"): "",
    }


def openpyxl_cached(path: Path) -> dict:
    """Cached values of every formula cell read by openpyxl (data_only), an independent reader."""
    formulas = openpyxl.load_workbook(path)
    values = openpyxl.load_workbook(path, data_only=True)
    found = {}
    for ws in formulas.worksheets:
        for row in ws.iter_rows():
            for cell in row:
                if isinstance(cell.value, str) and cell.value.startswith("="):
                    value = values[ws.title][cell.coordinate].value
                    if value is not None:
                        found[(ws.title, cell.coordinate)] = value
    return found


def test_cached_values_agree_with_openpyxl(tmp_path):
    workbook, expected = formula_book()
    workbook["Allocation"]["G1"] = '="a<b & \'c\'"'
    expected[("Allocation", "G1")] = "a<b & 'c'"
    target = tmp_path / "out.xlsx"
    xlsxio.save_workbook(workbook, target, cached_values=expected)
    assert xlsxio.read_cached_values(target) == expected
    assert openpyxl_cached(target) == {k: (str(v) if isinstance(v, xlsxio.ExcelError) else v)
                                       for k, v in expected.items()}


@needs_soffice
def test_cached_values_of_libreoffice_files_agree_with_openpyxl(tmp_path):
    from libreoffice import recalculate
    workbook, expected = formula_book()
    workbook.save(tmp_path / "plain.xlsx")
    saved = recalculate(tmp_path / "plain.xlsx", tmp_path / "lo")
    ours = xlsxio.read_cached_values(saved)
    assert ours == {k: (xlsxio.ExcelError(v) if isinstance(v, str) and v in xlsxio.ERROR_CODES
                        else v) for k, v in openpyxl_cached(saved).items()}
    assert ours[("Allocation", "D4")] == "worst case 0.053"  # LibreOffice's own result


# --------------------------------------------------------------------------------------------
# atomic saving and in-place mode
# --------------------------------------------------------------------------------------------

def test_failed_save_leaves_the_target_untouched(tmp_path, monkeypatch):
    target = tmp_path / "out.xlsx"
    workbook, expected = formula_book()
    xlsxio.save_workbook(workbook, target, cached_values=expected)
    before = digest(target)

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(files.os, "fsync", broken_fsync)
    workbook["Allocation"]["A2"] = 100.0
    with pytest.raises(OutputError, match="Cannot write .*No space left on device"):
        xlsxio.save_workbook(workbook, target, cached_values=expected)
    assert digest(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.xlsx"]


def test_failed_post_processing_leaves_the_target_untouched(tmp_path):
    target = tmp_path / "out.xlsx"
    target.write_bytes(b"previous results")
    workbook, expected = formula_book()
    # A1 holds the text 'sensitivity', no formula: the rewrite of the saved sheet's XML, after
    # openpyxl has written the package, refuses a cached value for it
    cached = {**expected, ("Allocation", "A1"): 1.0}
    with pytest.raises(ValueError, match="sheet 'Allocation' that hold no formula: A1$"):
        xlsxio.save_workbook(workbook, target, cached_values=cached)
    assert target.read_bytes() == b"previous results"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.xlsx"]


def test_save_keeps_the_permissions_of_a_replaced_file(tmp_path):
    target = tmp_path / "out.xlsx"
    workbook, _ = formula_book()
    xlsxio.save_workbook(workbook, target)
    target.chmod(0o640)
    xlsxio.save_workbook(workbook, target)
    assert target.stat().st_mode & 0o777 == 0o640


def test_replace_in_place_rotates_the_backups(tmp_path):
    source = user_formula_book(tmp_path / "in.xlsx")
    original = source.read_bytes()

    def write(path):
        loaded = xlsxio.load_for_update(path)
        loaded.workbook["Checks"]["B1"] = "updated"
        xlsxio.save_workbook(loaded.workbook, path, cached_values=loaded.carried_cached_values())

    first = xlsxio.replace_in_place(source, write)
    assert first == tmp_path / "in.xlsx.bak" and first.read_bytes() == original
    assert openpyxl.load_workbook(source)["Checks"]["B1"].value == "updated"
    updated = source.read_bytes()
    second = xlsxio.replace_in_place(source, write)
    assert second == tmp_path / "in.xlsx.bak" and second.read_bytes() == updated  # the newest
    assert (tmp_path / "in.xlsx.2.bak").read_bytes() == original  # the earlier one, moved on

    def failing(path):
        raise OutputError("disk full")
    before = source.read_bytes()
    with pytest.raises(OutputError):
        xlsxio.replace_in_place(source, failing)
    assert source.read_bytes() == before
    # every backup back under its name, nothing new
    assert (tmp_path / "in.xlsx.bak").read_bytes() == updated
    assert (tmp_path / "in.xlsx.2.bak").read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir() if "bak" in p.name) == ["in.xlsx.2.bak",
                                                                              "in.xlsx.bak"]


def test_load_for_update_rejects_non_workbooks(tmp_path):
    (tmp_path / "old.xls").write_bytes(b"\xd0\xcf\x11\xe0 legacy binary")
    with pytest.raises(WorkbookError, match="is not a spreadsheet tolalloc can read"):
        xlsxio.load_for_update(tmp_path / "old.xls")
    with pytest.raises(WorkbookError, match="no such file"):
        xlsxio.load_for_update(tmp_path / "missing.xlsx")


# --------------------------------------------------------------------------------------------
# round trip of a rich user workbook
# --------------------------------------------------------------------------------------------

IMAGE_ANCHOR = (
    '<xdr:oneCellAnchor xmlns:xdr="http://schemas.openxmlformats.org/drawingml/2006/spreadsheetDrawing" '
    'xmlns:a="http://schemas.openxmlformats.org/drawingml/2006/main" '
    'xmlns:r="http://schemas.openxmlformats.org/officeDocument/2006/relationships">'
    '<xdr:from><xdr:col>8</xdr:col><xdr:colOff>0</xdr:colOff><xdr:row>1</xdr:row><xdr:rowOff>0</xdr:rowOff>'
    '</xdr:from><xdr:ext cx="190500" cy="190500"/><xdr:pic><xdr:nvPicPr><xdr:cNvPr id="5" name="Logo"/>'
    '<xdr:cNvPicPr/></xdr:nvPicPr><xdr:blipFill><a:blip r:embed="rIdImage"/><a:stretch><a:fillRect/>'
    '</a:stretch></xdr:blipFill><xdr:spPr><a:prstGeom prst="rect"><a:avLst/></a:prstGeom></xdr:spPr>'
    '</xdr:pic><xdr:clientData/></xdr:oneCellAnchor>')

def rich_user_book(path: Path) -> Path:
    """A user workbook with what a results copy must keep (the chart: openpyxl writes a drawing)."""
    workbook = openpyxl.Workbook()
    sheet = workbook.active
    sheet.title = "Contributors"
    sheet.append(["name", "lower", "upper", "width"])
    for i, name in enumerate(["pin radius", "eccentricity", "pin circle"], start=2):
        sheet.append([name, -0.01 * i, 0.01 * i, f"=C{i}-B{i}"])
    sheet["A1"].font = Font(bold=True, color="FF1F4E79", size=12)
    sheet["B1"].fill = PatternFill("solid", fgColor="FFFFF2CC")
    sheet["B2"].number_format = "0.000"
    sheet.merge_cells("F1:H1")
    sheet["F1"] = "merged note"
    sheet["A2"].comment = Comment("measured on the CMM", "Engineer")
    validation = DataValidation(type="list", formula1='"normal,uniform,triangular"', allow_blank=True)
    sheet.add_data_validation(validation)
    validation.add("E2:E4")
    sheet["E2"] = "normal"
    sheet.column_dimensions["A"].width = 24.5
    sheet.column_dimensions["D"].width = 11.25
    workbook.defined_names["band_total"] = DefinedName("band_total", attr_text="Contributors!$D$2:$D$4")
    notes = workbook.create_sheet("My notes")
    notes["A1"] = "kept as typed"
    notes["B2"] = "=SUM(Contributors!D2:D4)"
    chart = BarChart()
    chart.title = "Widths"
    chart.add_data(Reference(sheet, min_col=4, min_row=1, max_row=4), titles_from_data=True)
    sheet.add_chart(chart, "J5")
    workbook.save(path)
    return path


def add_image(path: Path) -> None:
    """Add a PNG picture to the drawing of the first sheet by editing the package."""
    def add_rel(xml: bytes) -> bytes:
        rel = (b'<Relationship Id="rIdImage" Target="../media/image1.png" Type="http://schemas.'
               b'openxmlformats.org/officeDocument/2006/relationships/image"/>')
        return xml.replace(b"</Relationships>", rel + b"</Relationships>")
    patch_zip(path, {
        "xl/media/image1.png": tiny_png(),
        "xl/drawings/_rels/drawing1.xml.rels": add_rel,
        "xl/drawings/drawing1.xml": lambda xml: xml.replace(b"</wsDr>", IMAGE_ANCHOR.encode() + b"</wsDr>"),
        "[Content_Types].xml": lambda xml: xml.replace(
            b"<Default ", b'<Default Extension="png" ContentType="image/png"/><Default ', 1),
    })


def add_shape(path: Path) -> None:
    patch_zip(path, {"xl/drawings/drawing1.xml":
                     lambda xml: xml.replace(b"</wsDr>", SHAPE_ANCHOR.encode() + b"</wsDr>")})


def test_round_trip_keeps_the_users_workbook(tmp_path):
    source = rich_user_book(tmp_path / "user.xlsx")
    add_image(source)
    before = digest(source)
    loaded = xlsxio.load_for_update(source)
    target = tmp_path / "user.results.xlsx"
    xlsxio.save_workbook(loaded.workbook, target, cached_values=loaded.carried_cached_values())
    assert digest(source) == before

    original = openpyxl.load_workbook(source)
    result = openpyxl.load_workbook(target)
    assert result.sheetnames == ["Contributors", "My notes"]
    for sheet in original.worksheets:
        written = result[sheet.title]
        assert written.max_row == sheet.max_row and written.max_column == sheet.max_column
        for row in sheet.iter_rows():
            for cell in row:
                other = written[cell.coordinate]
                assert other.value == cell.value, cell.coordinate
                assert other.number_format == cell.number_format, cell.coordinate
                # StyleProxy objects compare only after unwrapping (copy returns the style itself)
                assert copy.copy(other.font) == copy.copy(cell.font), cell.coordinate
                assert copy.copy(other.fill) == copy.copy(cell.fill), cell.coordinate
        assert sorted(map(str, written.merged_cells.ranges)) == sorted(map(str, sheet.merged_cells.ranges))
        assert {k: d.width for k, d in written.column_dimensions.items()} == \
            {k: d.width for k, d in sheet.column_dimensions.items()}
    # the features as built, not only as openpyxl read them back
    contributors = result["Contributors"]
    assert contributors["D3"].value == "=C3-B3"
    assert contributors["A1"].font.b and contributors["A1"].font.color.rgb == "FF1F4E79"
    assert contributors["B1"].fill.fgColor.rgb == "FFFFF2CC"
    assert contributors["B2"].number_format == "0.000"
    assert [str(r) for r in contributors.merged_cells.ranges] == ["F1:H1"]
    assert (contributors["A2"].comment.text, contributors["A2"].comment.author) == \
        ("measured on the CMM", "Engineer")
    [validation] = contributors.data_validations.dataValidation
    assert (validation.type, validation.formula1, str(validation.sqref)) == \
        ("list", '"normal,uniform,triangular"', "E2:E4")
    assert result.defined_names["band_total"].attr_text == "Contributors!$D$2:$D$4"
    assert contributors.column_dimensions["A"].width == 24.5
    assert contributors.column_dimensions["D"].width == 11.25
    assert result["My notes"]["B2"].value == "=SUM(Contributors!D2:D4)"
    assert len(contributors._charts) == 1
    with zipfile.ZipFile(target) as archive:
        assert any(n.startswith("xl/charts/chart") for n in archive.namelist())
        has_image = any(n.startswith("xl/media/") for n in archive.namelist())

    if HAVE_PILLOW:
        assert has_image and len(contributors._images) == 1
    else:
        # openpyxl drops pictures without Pillow: the loss must be reported
        assert not has_image
        assert any("picture" in m and '"Logo"' in m and "Pillow" in m and "'Contributors'" in m
                   for m in loaded.losses), loaded.losses
    assert any("1 chart" in m and "re-written" in m for m in loaded.losses), loaded.losses


def test_drawn_shape_is_reported_and_input_untouched(tmp_path):
    source = rich_user_book(tmp_path / "shapes.xlsx")
    add_shape(source)
    before = digest(source)
    losses = xlsxio.detect_losses(source)
    [shape] = [m for m in losses if "shape" in m]
    assert shape.startswith("Sheet 'Contributors': 1 shape (\"Rounded Rectangle 1\") in "
                            "xl/drawings/drawing1.xml will be dropped")
    loaded = xlsxio.load_for_update(source)
    assert shape in loaded.losses
    target = tmp_path / "shapes.results.xlsx"
    xlsxio.save_workbook(loaded.workbook, target)
    assert digest(source) == before
    # the claim is true: the output has lost the shape (and kept the chart)
    output_drawing = member(target, "xl/drawings/drawing1.xml")
    assert "Rounded Rectangle 1" not in output_drawing and "chart" in output_drawing
    assert xlsxio.detect_losses(target) == [m for m in xlsxio.detect_losses(target) if "shape" not in m]


def test_plain_workbook_reports_no_losses(tmp_path):
    workbook, _ = formula_book()
    workbook.save(tmp_path / "plain.xlsx")
    assert xlsxio.detect_losses(tmp_path / "plain.xlsx") == []


def test_detects_macros_extensions_and_package_parts(tmp_path):
    source = plain_book(tmp_path / "book.xlsx")
    sparkline_ext = (
        b'<extLst><ext uri="{05C60535-1F16-4fd2-B633-F4F36F0B64E0}" '
        b'xmlns:x14="http://schemas.microsoft.com/office/spreadsheetml/2009/9/main">'
        b'<x14:sparklineGroups><x14:sparklineGroup/></x14:sparklineGroups></ext></extLst></worksheet>')
    patch_zip(source, {
        "xl/vbaProject.bin": b"\x00fake vba",
        "xl/worksheets/sheet1.xml": lambda xml: xml.replace(b"</worksheet>", sparkline_ext),
        "xl/slicers/slicer1.xml": b"<slicers/>",
        "xl/threadedComments/threadedComment1.xml": b"<ThreadedComments/>",
    })
    losses = xlsxio.detect_losses(source)
    assert any(m.startswith("Workbook: VBA macros in xl/vbaProject.bin will be dropped") for m in losses)
    assert "Sheet 'Sheet': sparklines in xl/worksheets/sheet1.xml will be dropped." in losses
    assert any("slicers in xl/slicers/slicer1.xml" in m for m in losses)
    assert any("threaded comments" in m and "plain note" in m for m in losses)
    assert not any("VBA" in m for m in xlsxio.detect_losses(source, keep_vba=True))


def macro_book(path: Path) -> Path:
    """A .xlsm package: a plain workbook plus a VBA project part, its relationship and content type."""
    plain_book(path)
    vba_type = "application/vnd.ms-office.vbaProject"
    patch_zip(path, {
        "xl/vbaProject.bin": b"\xd0\xcf\x11\xe0 stand-in VBA project",
        "[Content_Types].xml": lambda xml: xml.replace(
            b"application/vnd.openxmlformats-officedocument.spreadsheetml.sheet.main+xml",
            b"application/vnd.ms-excel.sheet.macroEnabled.main+xml").replace(
            b"<Default ", f'<Default Extension="bin" ContentType="{vba_type}"/><Default '.encode(), 1),
        "xl/_rels/workbook.xml.rels": lambda xml: xml.replace(b"</Relationships>", (
            b'<Relationship Id="rIdVba" Target="vbaProject.bin" Type="http://schemas.microsoft.com/'
            b'office/2006/relationships/vbaProject"/></Relationships>')),
    })
    return path


def test_macros_are_kept_in_an_xlsm_output(tmp_path):
    source = macro_book(tmp_path / "tool.xlsm")
    loaded = xlsxio.load_for_update(source)
    assert loaded.keep_vba and loaded.losses == []
    target = xlsxio.default_output_path(source)
    assert target.name == "tool.results.xlsm"
    xlsxio.save_workbook(loaded.workbook, target)
    with zipfile.ZipFile(target) as archive:
        assert archive.read("xl/vbaProject.bin") == b"\xd0\xcf\x11\xe0 stand-in VBA project"
        assert b"macroEnabled" in archive.read("[Content_Types].xml")
    # an .xlsx output cannot hold them: dropped, and said so
    dropped = xlsxio.load_for_update(source, output_path=tmp_path / "plain.xlsx")
    assert not dropped.keep_vba
    assert any("VBA macros" in m and "dropped" in m for m in dropped.losses)


@needs_soffice
def test_written_workbook_renders_to_pdf(tmp_path):
    from libreoffice import to_pdf
    workbook, expected = formula_book()
    xlsxio.save_workbook(workbook, tmp_path / "out.xlsx", cached_values=expected)
    pdf = to_pdf(tmp_path / "out.xlsx", tmp_path / "pdf")
    assert pdf.read_bytes().startswith(b"%PDF-")


def test_unwritable_folder_is_an_output_error(tmp_path, monkeypatch):
    # simulated: the tests may run as root, which ignores folder permissions
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(files.os, "open", refuse)
    workbook, _ = formula_book()
    with pytest.raises(OutputError, match="Cannot write in the folder .*Permission denied"):
        xlsxio.save_workbook(workbook, tmp_path / "out.xlsx")
    assert list(tmp_path.iterdir()) == []


def test_numpy_and_date_cached_values(tmp_path):
    import datetime
    import numpy as np
    workbook = openpyxl.Workbook()
    sheet = workbook.active
    for row, formula in enumerate(["=0.1+0.2", "=2^40", "=1=1", "=DATE(2024,2,29)"], start=1):
        sheet.cell(row, 1, formula)
    cached = {("Sheet", "A1"): np.float64(0.1) + np.float64(0.2), ("Sheet", "A2"): np.int64(2**40),
              ("Sheet", "A3"): np.bool_(True), ("Sheet", "A4"): datetime.datetime(2024, 2, 29)}
    xlsxio.save_workbook(workbook, tmp_path / "out.xlsx", cached_values=cached)
    read = xlsxio.read_cached_values(tmp_path / "out.xlsx")
    assert read[("Sheet", "A1")] == 0.30000000000000004  # repr round-trips the double exactly
    assert read[("Sheet", "A2")] == 1099511627776 and read[("Sheet", "A3")] is True
    # 1900 date system: serial 45351 is 2024-02-29 (Excel: =DATEVALUE("2024-02-29") -> 45351)
    assert read[("Sheet", "A4")] == 45351


def test_a_workbook_saved_again_during_a_run_is_not_annotated(tmp_path):
    """The results copy is built from the file as the reader read it: a file saved again in
    between (its SHA-256 differs) is refused, not silently mixed with the old run's results."""
    import shutil as _shutil

    from tolalloc.errors import OutputError
    from tolalloc.pipeline import RunOptions, run
    from tolalloc.reader import read_workbook
    from tolalloc.writer import write_results

    source = tmp_path / "gap.xlsx"
    _shutil.copy(Path(__file__).resolve().parents[1] / "samples" / "motor-assembly-gap.xlsx", source)
    result = run(read_workbook(source), RunOptions(samples=1000, seed=1))
    book = openpyxl.load_workbook(source)
    book["Contributors"]["E2"] = -0.5
    book.save(source)
    with pytest.raises(OutputError, match="changed after tolalloc read it"):
        write_results(result, tmp_path / "out.xlsx")


# --------------------------------------------------------------------------------------------
# untrusted paths and killed runs
# --------------------------------------------------------------------------------------------

def _sample(folder: Path) -> Path:
    import shutil as _shutil

    target = folder / "gap.xlsx"
    _shutil.copy(Path(__file__).resolve().parents[1] / "samples" / "motor-assembly-gap.xlsx",
                 target)
    return target


def test_no_writing_through_a_symbolic_link_unless_forced(tmp_path, capsys):
    from tolalloc.cli import main

    source = _sample(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    link = tmp_path / "out.xlsx"
    link.symlink_to(elsewhere / "target.xlsx")
    assert main(["run", str(source), "-o", str(link)]) == 2
    assert f"is a symbolic link to '{elsewhere / 'target.xlsx'}'" in capsys.readouterr().err
    assert not (elsewhere / "target.xlsx").exists()
    assert main(["run", str(source), "-o", str(link), "--force"]) == 0
    assert (elsewhere / "target.xlsx").exists() and link.is_symlink()


def test_pipes_are_neither_read_nor_written(tmp_path, capsys):
    import os as _os

    from tolalloc.cli import main

    fifo = tmp_path / "pipe.xlsx"
    _os.mkfifo(fifo)
    assert main(["check", str(fifo)]) == 2
    assert "is not a regular file (a pipe, a device or a socket)" in capsys.readouterr().err
    assert main(["run", str(_sample(tmp_path)), "-o", str(fifo), "--force"]) == 2
    assert "is not a regular file" in capsys.readouterr().err


def test_a_path_the_system_refuses_is_an_output_error(tmp_path, capsys):
    from tolalloc.cli import main

    assert main(["run", str(_sample(tmp_path)), "-o", str(tmp_path / ("a" * 300 + ".xlsx"))]) == 2
    assert "cannot be used (File name too long)" in capsys.readouterr().err


def test_stale_temporaries_of_killed_runs_are_removed(tmp_path):
    import os as _os
    import time as _time

    target = tmp_path / "out.xlsx"
    stale = tmp_path / ".out.xlsx.0123abcd.tmp"   # left by a run killed before its rename
    fresh = tmp_path / ".out.xlsx.89abcdef.tmp"   # a concurrent run's, still being written
    other = tmp_path / ".notes.txt.0123abcd.tmp"  # not ours
    for path in (stale, fresh, other):
        path.write_bytes(b"")
    old = _time.time() - 2 * files.STALE_TEMPORARY_SECONDS
    _os.utime(stale, (old, old))
    _os.utime(other, (old, old))
    xlsxio.save_workbook(openpyxl.Workbook(), target)
    assert not stale.exists() and fresh.exists() and other.exists() and target.exists()


def test_in_place_keeps_the_newest_three_backups(tmp_path):
    source = tmp_path / "book.xlsx"
    source.write_bytes(b"version 0")
    for run in range(1, 6):  # run n writes "version n"; its backup holds version n - 1
        xlsxio.replace_in_place(source, lambda path: path.write_bytes(f"version {run}".encode()))
    assert source.read_bytes() == b"version 5"
    backups = {p.name: p.read_bytes() for p in tmp_path.iterdir() if "bak" in p.name}
    assert backups == {"book.xlsx.bak": b"version 4", "book.xlsx.2.bak": b"version 3",
                       "book.xlsx.3.bak": b"version 2"}


def test_a_nan_in_a_number_cell_is_named(tmp_path):
    from tolalloc.errors import WorkbookError
    from tolalloc.reader import read_workbook

    source = _sample(tmp_path)
    with zipfile.ZipFile(source) as archive:
        parts = {name: archive.read(name) for name in archive.namelist()}
    sheet = next(n for n in parts if n.startswith("xl/worksheets/") and b"Contributors" not in n.encode()
                 and b"<c r=\"E2\"" in parts[n])
    parts[sheet] = re.sub(rb'(<c r="E2"[^>]*>)<v>[^<]*</v>', rb"\1<v>nan</v>", parts[sheet])
    damaged = tmp_path / "nan.xlsx"
    with zipfile.ZipFile(damaged, "w") as archive:
        for name, data in parts.items():
            archive.writestr(name, data)
    with pytest.raises(WorkbookError) as caught:
        read_workbook(damaged)
    assert caught.value.problems == [
        "Contributors!E2: the file stores 'nan' in this number cell, which is not a finite "
        "number; type the value again (lower end of the deviation band in mm)"]
