"""The report's one static page: no scripts, no network, images beside it, readable from a
phone's width (390 px) up: nothing is wider than the page; tables scroll inside their own box and
side-by-side tables stack."""

from __future__ import annotations

import dataclasses
import html
from collections.abc import Callable
from typing import Any

import pandas as pd

STYLE = """
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0; color: #222;
       background: #fafafa; }
main { max-width: 1100px; margin: 0 auto; padding: 1.5rem 2rem 4rem; background: #fff;
       overflow-wrap: break-word; }
@media (max-width: 600px) { main { padding: 1rem .75rem 3rem; } }
h1 { margin-bottom: .2rem; } h2 { border-bottom: 2px solid #ddd; padding-bottom: .2rem;
margin-top: 2.2rem; } h3 { margin: 1.2rem 0 .4rem; font-size: 1rem; }
nav a { margin-right: .9rem; } p.note { color: #555; font-size: .9rem; }
p.headline { font-size: 1.05rem; font-weight: 600; background: #eef5ee; padding: .6rem .8rem;
             border-left: 4px solid #4a7; }
img { max-width: 100%; height: auto; display: block; margin: .6rem 0; border: 1px solid #eee; }
.scroll { overflow-x: auto; max-width: 100%; }
.tall { max-height: 32rem; overflow-y: auto; }
table.data { border-collapse: collapse; font-size: .82rem; font-variant-numeric: tabular-nums; }
table.data th, table.data td { padding: .2rem .55rem; border-bottom: 1px solid #e5e5e5;
                               text-align: right; white-space: nowrap; }
table.data th { background: #f2f2f2; position: sticky; top: 0; }
table.data td:first-child, table.data th:first-child { text-align: left; }
table.data tr.chosen td { background: #fde0dd; font-weight: 600; }
table.kv td, table.kv th { text-align: left; white-space: normal; }
table.kv td:first-child { width: 9rem; }
.grid { display: grid; grid-template-columns: repeat(auto-fit, minmax(min(480px, 100%), 1fr));
        gap: 0 1.5rem; }
.grid > * { min-width: 0; }
"""


@dataclasses.dataclass
class Section:
    id: str
    title: str
    parts: list[str] = dataclasses.field(default_factory=list)

    def text(self, words: str, *, note: bool = False) -> Section:
        self.parts.append(f'<p{" class=note" if note else ""}>{html.escape(words)}</p>')
        return self

    def image(self, src: str, alt: str) -> Section:
        self.parts.append(f'<img src="{html.escape(src)}" alt="{html.escape(alt)}">')
        return self

    def table(self, frame: pd.DataFrame, table_id: str, **options: Any) -> Section:
        self.parts.append(table_html(frame, table_id, **options))
        return self

    def raw(self, markup: str) -> Section:
        self.parts.append(markup)
        return self

    def render(self) -> str:
        return (f'<section id="{self.id}"><h2>{html.escape(self.title)}</h2>\n'
                + "\n".join(self.parts) + "\n</section>")


def table_html(frame: pd.DataFrame, table_id: str, *, caption: str | None = None,
               tall: bool = False, mark: str | None = None, digits: int = 4,
               key_value: bool = False) -> str:
    """A scrollable data table with an optional caption; the rows whose boolean column `mark` is
    true are highlighted (class "chosen")."""
    marked = frame[mark].eq(True).tolist() if mark else [False] * len(frame)
    cell = _formatter(digits)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    rows = []
    for chosen, values in zip(marked, frame.itertuples(index=False, name=None), strict=True):
        cells = "".join(f"<td>{html.escape(cell(v))}</td>" for v in values)
        rows.append(f'<tr class="chosen">{cells}</tr>' if chosen else f"<tr>{cells}</tr>")
    classes = "data kv" if key_value else "data"
    body = (f'<table id="{html.escape(table_id)}" class="{classes}">\n'
            f"<thead><tr>{head}</tr></thead>\n<tbody>\n" + "\n".join(rows) + "\n</tbody>\n</table>")
    title = f"<h3>{html.escape(caption)}</h3>" if caption else ""
    return f'{title}<div class="scroll{" tall" if tall else ""}">{body}</div>'


def _formatter(digits: int) -> Callable[[object], str]:
    """A cell's text: floats to `digits` places, missing values blank, anything else as str()."""
    def format_cell(value: object) -> str:
        if value is None or (pd.api.types.is_scalar(value) and pd.isna(value)):
            return ""
        if isinstance(value, bool) or not isinstance(value, float):
            return str(value)
        return f"{value:.{digits}f}"
    return format_cell


def page(title: str, subtitle: str, sections: list[Section], headline: str = "") -> str:
    """The whole page; `headline`, if given, is the one-sentence answer under the title."""
    nav = " ".join(f'<a href="#{s.id}">{html.escape(s.title)}</a>' for s in sections)
    answer = f'<p id="headline" class="headline">{html.escape(headline)}</p>' if headline else ""
    return (f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>\n<body><main>\n"
            f"<h1>{html.escape(title)}</h1>{answer}<p>{html.escape(subtitle)}</p><nav>{nav}</nav>\n"
            + "\n".join(s.render() for s in sections) + "\n</main></body></html>\n")
