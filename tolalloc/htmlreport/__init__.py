"""Yield reports people share: one self-contained HTML page, and the same page as a PDF.

:func:`write_report` takes a run (its JSON document, what ``tolalloc run --json`` prints), a
results workbook written by ``tolalloc run`` (read back from its tables,
:mod:`.readback`), or a batch (``tolalloc batch --json``, its summary workbook, a folder
holding its document, or a :class:`tolalloc.batch.BatchResult`), and writes

* an HTML file that needs no network to view: the CSS inline, every figure an SVG inline as a
  ``data:`` image (its text in DejaVu Sans, else Verdana or the viewer's sans-serif,
  :mod:`.plots`), no script;
  readable on a phone (one column under 40 rem, wide tables scroll) and printable on A4 or
  Letter (``@page``; figures, key-value blocks and table rows are not split across pages,
  table headers repeat);
* optionally the PDF of the same page, rendered by WeasyPrint, which is not allowed to fetch
  anything but the page's own ``data:`` images; its figures, a run's and a batch's, are PNG
  images in it (``render_html(..., raster=True)``: WeasyPrint draws an SVG's paths one by one
  in Python, and WeasyPrint 64 sets an SVG's text several times too large), and the page
  is given to WeasyPrint without the markup only a browser uses (``render._print_markup``:
  the same layout with fewer boxes to style and lay out).

The order is the one of the capability reports of the field (3DCS, CETOL, Minitab's
capability sixpack): the verdict of the design as submitted (pass / at risk / fail with the
sentence that says why and the next steps) with the allocated bands' verdict inside it, the
window and key figures, the stack numbers per set of bands, the
observed (Monte Carlo) and expected (exact, else normal approximation) yield and ppm per
side, the histogram with the limits, the shaded tails and the fitted normal, the stage
breakdown (RV reducer), the contributor Pareto with its cumulative line (top 30 and the
rest summed), the allocation table, the profile curve, the measured rows' capability table
and, per row, its histogram, normal probability plot, I-MR chart and capability figures as Minitab's
Capability Sixpack shows them (templates/_capability.j2), and the traceability block (input files with SHA-256, tool version, seed, samples, dates,
settings). A batch report opens with the supplier comparison, then one section per file.

Every number is the document's, rounded by the workbook's rules (:mod:`.formatting`), and
carries ``data-key`` (its dotted path in the document) and ``data-value`` attributes; values
the report derives are marked ``data-derived`` (:mod:`.view`).
"""
from __future__ import annotations

from .readback import load
from .render import (PAPERS, PDF_INSTALL, PLOT_RANGE, ReportFiles, check_available,
                     check_report_path, check_report_paths, render_html, write_pdf,
                     write_report)

__all__ = ["write_report", "render_html", "write_pdf", "check_report_path", "check_report_paths",
           "check_available",
           "ReportFiles", "load", "PAPERS", "PDF_INSTALL", "PLOT_RANGE"]
