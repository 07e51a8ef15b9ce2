"""The report's one static page: no scripts, no network, images beside it, readable at laptop width."""

from __future__ import annotations

import dataclasses
import html

import pandas as pd

STYLE = """
body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0; color: #222;
       background: #fafafa; }
main { max-width: 1100px; margin: 0 auto; padding: 1.5rem 2rem 4rem; background: #fff; }
h1 { margin-bottom: .2rem; } h2 { border-bottom: 2px solid #ddd; padding-bottom: .2rem;
margin-top: 2.2rem; } h3 { margin: 1.2rem 0 .4rem; font-size: 1rem; }
nav a { margin-right: .9rem; } p.note { color: #555; font-size: .9rem; }
img { max-width: 100%; height: auto; display: block; margin: .6rem 0; border: 1px solid #eee; }
.scroll { overflow-x: auto; max-width: 100%; }
.tall { max-height: 32rem; overflow-y: auto; }
table.data { border-collapse: collapse; font-size: .82rem; font-variant-numeric: tabular-nums; }
table.data th, table.data td { padding: .2rem .55rem; border-bottom: 1px solid #e5e5e5;
                               text-align: right; white-space: nowrap; }
table.data th { background: #f2f2f2; position: sticky; top: 0; }
table.data td:first-child, table.data th:first-child { text-align: left; }
table.data tr.chosen td { background: #fde0dd; font-weight: 600; }
table.kv td, table.kv th { text-align: left; white-space: normal; } table.kv td:first-child { width: 9rem; }
.grid { display: grid; grid-template-columns: repeat(auto-fit, minmax(480px, 1fr)); gap: 0 1.5rem; }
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

    def table(self, frame: pd.DataFrame, table_id: str, **options) -> Section:
        self.parts.append(table_html(frame, table_id, **options))
        return self

    def raw(self, markup: str) -> Section:
        self.parts.append(markup)
        return self

    def render(self) -> str:
        return (f'<section id="{self.id}"><h2>{html.escape(self.title)}</h2>\n'
                + "\n".join(self.parts) + "\n</section>")


def table_html(frame: pd.DataFrame, table_id: str, *, caption: str | None = None,
               tall: bool = False, chosen_rows: list[int] | None = None, digits: int = 4,
               key_value: bool = False) -> str:
    """A scrollable data table with an optional caption; `chosen_rows` are highlighted."""
    frame = frame.astype(object).where(frame.notna(), "")  # None and NaN print as blanks
    body = frame.to_html(index=False, table_id=table_id, classes="data kv" if key_value else "data",
                         border=0, escape=True,
                         formatters={c: _formatter(digits) for c in frame.columns})
    for row in chosen_rows or []:
        body = _mark_row(body, row)
    head = f"<h3>{html.escape(caption)}</h3>" if caption else ""
    return f'{head}<div class="scroll{" tall" if tall else ""}">{body}</div>'


def _formatter(digits: int):
    def format_cell(value) -> str:
        if isinstance(value, bool) or not isinstance(value, float):
            return str(value)
        return f"{value:.{digits}f}"
    return format_cell


def _mark_row(table_html: str, index: int) -> str:
    """Add class="chosen" to body row `index` (pandas gives the header row a style attribute)."""
    parts = table_html.split("<tr>")  # parts[i + 1] starts body row i
    if not 0 <= index < len(parts) - 1:
        return table_html
    return "<tr>".join(parts[:index + 1]) + '<tr class="chosen">' + "<tr>".join(parts[index + 1:])


def page(title: str, subtitle: str, sections: list[Section]) -> str:
    nav = " ".join(f'<a href="#{s.id}">{html.escape(s.title)}</a>' for s in sections)
    return (f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>\n<body><main>\n"
            f"<h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p><nav>{nav}</nav>\n"
            + "\n".join(s.render() for s in sections) + "\n</main></body></html>\n")
