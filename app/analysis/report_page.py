"""What every report writes the same way: CSV cells, the HTML page's style, tables and embedded figures.

Used by the study report (:mod:`twinscope.app.analysis.report`) and the sweep report
(:mod:`twinscope.app.analysis.sweep_report`). An empty number (None, NaN) is an empty CSV field and an
empty table cell; figures are embedded as PNG data, so a page opens offline.
"""

from __future__ import annotations

import base64
import csv
import html
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from twinscope.app.analysis.report_data import ReportError
from twinscope.app.analysis.report_figures import FigureFile

__all__ = ["STYLE", "csv_cell", "escape", "figures_html", "listed", "make_folder", "number", "table", "write_csv"]

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 72em; margin: 1em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; }
.synthetic { background: #fff3cd; border: 1px solid #e0c060; padding: 0.5em 0.8em; }
.problems li { color: #8a1c1c; }
code { font-size: 0.9em; }
"""


def make_folder(out: Path) -> None:
    """Create the report folder `out` (and its parents) if needed."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create the report folder {out}: {exc.strerror}") from exc


def csv_cell(value: Any) -> str:
    """A CSV field: empty for None and NaN, floats in full (``repr``)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """A header of `columns`, then one line per row (its values in the columns' order)."""
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([csv_cell(value) for value in row])


def escape(value: object) -> str:
    return html.escape(str(value))


def listed(items: Sequence[str], lead: str, none: str) -> str:
    """A lead paragraph and the items as an HTML list (escaped); `none` alone when there are none."""
    if not items:
        return f"<p>{none}</p>"
    return f'<p>{lead}</p><ul class="problems">' + "".join(f"<li>{escape(item)}</li>" for item in items) + "</ul>"


def number(value: float | None, digits: int = 4) -> str:
    """`value` to `digits` significant digits; empty for None and NaN."""
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


def table(header: Sequence[str], rows: Iterable[Sequence[str]], numeric: Sequence[bool] | None = None) -> str:
    """An HTML table; `rows` hold HTML already escaped, `numeric` right-aligns a column."""
    numeric = numeric or [False] * len(header)
    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f'<td class="num">{c}</td>' if num else f"<td>{c}</td>" for c, num in zip(row, numeric, strict=True)) + "</tr>"
        for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def figures_html(figures: Sequence[FigureFile]) -> str:
    """Each figure embedded (PNG data), its caption and links to its files."""
    blocks = []
    for f in figures:
        data_uri = "data:image/png;base64," + base64.b64encode(f.png_bytes).decode("ascii")
        blocks.append(
            f'<figure id="{escape(f.stem)}"><img src="{data_uri}" alt="{escape(f.caption)}">'
            f'<figcaption>{escape(f.caption)} Files: <a href="{escape(f.png.name)}">{escape(f.png.name)}</a>, '
            f'<a href="{escape(f.svg.name)}">{escape(f.svg.name)}</a>.</figcaption></figure>'
        )
    return "\n".join(blocks)
