"""Self-contained HTML reports: tables and embedded figures, no external files.

Stages contribute ``(heading, html)`` sections; figures are embedded as
base64 PNG data URIs so ``report.html`` can be mailed or archived alone.
matplotlib is imported only when a figure is made, with the Agg backend.
"""

from __future__ import annotations

import base64
import html
import io
from typing import Any, Iterable, Sequence

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.6em;margin-bottom:0.2em} h2{border-bottom:1px solid #ccc;padding-bottom:0.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.9em} th,td{border:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3} td.num{text-align:right;font-variant-numeric:tabular-nums}
.hit{color:#2a7d2a}.miss{color:#a65e00}.failed{color:#b00020;font-weight:bold}
.muted{color:#777;font-size:0.85em} img{max-width:100%} code{background:#f5f5f5;padding:0 3px}
"""


def escape(value: Any) -> str:
    """HTML-escape ``str(value)``."""
    return html.escape(str(value), quote=True)


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], numeric: Sequence[int] = ()) -> str:
    """An HTML table; columns listed in ``numeric`` are right-aligned."""
    head = "".join(f"<th>{escape(h)}</th>" for h in headers)
    body = []
    for row in rows:
        cells = []
        for i, cell in enumerate(row):
            cls = ' class="num"' if i in numeric else ""
            cells.append(f"<td{cls}>{cell if isinstance(cell, Raw) else escape(cell)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


class Raw(str):
    """A string already in HTML (not escaped by :func:`table`)."""


def chosen_first(items, chosen, key=lambda item: item) -> list:
    """``items`` with the one whose ``key`` is ``chosen`` first (the scored model leads its table)."""
    items = list(items)
    return sorted(items, key=lambda item: key(item) != chosen)  # stable: the others keep their order


def candidate_cell(name: str, chosen: bool, ok: bool = True) -> Raw:
    """A candidate's name: bold with a marker when it is the chosen (scored) model, struck when it failed."""
    if chosen:
        return Raw(f"<b>&#9654; {escape(name)}</b>")
    if not ok:
        return Raw(f"<s>{escape(name)}</s>")
    return Raw(escape(name))


def state_cell(state: str) -> Raw:
    """A candidate's state, styled: chosen in green, failed / rejected in red (so their numbers are not read
    as results)."""
    low = state.lower()
    if low.startswith("chosen"):
        return Raw(f"<span class='hit'><b>{escape(state)}</b></span>")
    if low.startswith(("failed", "rejected")):
        return Raw(f"<span class='failed'>{escape(state.upper() if low == 'failed' else state)}</span>")
    return Raw(escape(state))


def figure_png(fig, dpi: int = 110) -> bytes:
    """PNG bytes of a matplotlib figure (closed afterwards), tick labels decluttered at the saved size.

    Every report figure goes through here, so no tick labels on one axis overlap in any of them
    (:func:`pipeline.figure_ticks.declutter`, drawn at ``dpi`` as saved).
    """
    import matplotlib.pyplot as plt

    from . import figure_ticks

    fig.set_dpi(dpi)
    figure_ticks.declutter(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def img_tag(png: bytes, alt: str = "") -> str:
    """An ``<img>`` with the PNG embedded as a data URI."""
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{escape(alt)}" src="data:image/png;base64,{data}">'


def log_axis(ax, which: str = "x") -> None:
    """Log scale with readable tick labels: :func:`pipeline.figure_ticks.log_axis` (every figure uses it)."""
    from .figure_ticks import log_axis as _log_axis

    _log_axis(ax, which)


def new_figure(width: float = 7.0, height: float = 3.2):
    """A matplotlib figure on the Agg backend (headless)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.figure(figsize=(width, height))


def timing_figure(records: list[dict]) -> bytes:
    """Horizontal bars of per-stage wall time, coloured by cache hit or computed."""
    fig = new_figure(6.5, 0.5 + 0.45 * max(1, len(records)))
    ax = fig.add_subplot(111)
    names = [r["name"] for r in records]
    secs = [r["seconds"] for r in records]
    colours = ["#2a7d2a" if r["cache_hit"] else ("#b00020" if r["status"] == "failed" else "#1f77b4") for r in records]
    ax.barh(names, secs, color=colours)
    ax.invert_yaxis()
    ax.set_xlabel("wall time [s] (green: cache hit, blue: computed, red: failed)")
    for y, s in enumerate(secs):
        ax.text(s, y, f" {s:.2f} s", va="center", fontsize=8)
    return figure_png(fig)


def page(title: str, sections: list[tuple[str, str]], subtitle: str = "") -> str:
    """A complete HTML document with a heading and the given sections."""
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{escape(title)}</h1>",
    ]
    if subtitle:
        parts.append(f"<p class='muted'>{escape(subtitle)}</p>")
    for heading, body in sections:
        parts.append(f"<h2>{escape(heading)}</h2>{body}")
    parts.append("</body></html>")
    return "\n".join(parts)
