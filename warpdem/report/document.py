"""A report as a list of blocks (headings, paragraphs, tables, figures, lists, code), written as
Markdown and as a self-contained HTML page with the same content.

Paragraph text uses a small Markdown subset that both outputs render: ``**bold**``, ``*italic*``,
```code```, and ``[text](url)`` links. Figures are files; the report links them relative to its own folder.
"""

from __future__ import annotations

import html
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

__all__ = ["Report", "Table", "fmt", "fmt_printed"]


def fmt(value: Any, digits: int = 4) -> str:
    """A cell as text: text as it is, integers and integral floats without decimals, other floats
    with ``digits`` significant digits (no exponent for ordinary sizes), NaN/None as an empty cell."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int) or (hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "iu"):
        return str(int(value))
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(v):
        return "" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    if 1e-4 <= abs(v) < 1e6:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(v)))))
        return f"{v:.{decimals}f}"
    return f"{v:.{digits - 1}e}"


def fmt_printed(value: Any) -> str:
    """A published number as it was printed (shortest form: 71.3, 1840.91, 0.0091), '' for NaN."""
    if value is None or isinstance(value, str):
        return value or ""
    v = float(value)
    return f"{v:.10g}" if math.isfinite(v) else ""


@dataclass
class Table:
    """A table: a header and rows of cells (already text), an optional caption and notes."""

    header: list[str]
    rows: list[list[str]]
    caption: str = ""
    notes: list[str] = field(default_factory=list)

    @classmethod
    def from_frame(cls, frame, *, caption: str = "", digits: int | dict = 4, index: bool = False, notes=()):
        """From a pandas DataFrame; ``digits`` per column (dict) or for all."""
        cols = list(frame.columns)
        header = ([frame.index.name or ""] if index else []) + [str(c) for c in cols]
        rows = []
        for idx, row in frame.iterrows():
            cells = [fmt(idx)] if index else []
            for c in cols:
                d = digits.get(c, 4) if isinstance(digits, dict) else digits
                cells.append(fmt(row[c], d))
            rows.append(cells)
        return cls(header, rows, caption, list(notes))


_INLINE = [
    (re.compile(r"`([^`]+)`"), r"<code>\1</code>"),
    (re.compile(r"\*\*([^*]+)\*\*"), r"<strong>\1</strong>"),
    (re.compile(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])"), r"<em>\1</em>"),
    (re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)"), r'<a href="\2">\1</a>'),
]


def _inline_html(text: str) -> str:
    out = html.escape(text, quote=False)
    for pattern, repl in _INLINE:
        out = pattern.sub(repl, out)
    return out


def _md_plain(text: str) -> str:
    """Text that Markdown must show as written (equations hold ``*``)."""
    return re.sub(r"([*_\[\]])", r"\\\1", str(text))


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; max-width: 1100px;
       margin: 2em auto; padding: 0 1em; line-height: 1.45; color: #222; }
h1 { border-bottom: 2px solid #444; } h2 { border-bottom: 1px solid #bbb; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
caption { caption-side: top; text-align: left; font-weight: bold; padding: 4px 0; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; } pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: 0.4em 0.8em; }
.tnote { font-size: 0.85em; color: #444; margin: 0.2em 0 1em 0; }
"""


class Report:
    """Blocks in order; :meth:`write` gives ``report.md`` and ``report.html``."""

    def __init__(self, title: str):
        self.title = title
        self.blocks: list[tuple[str, Any]] = []

    # -- building ------------------------------------------------------------------------------

    def heading(self, text: str, level: int = 2) -> Report:
        self.blocks.append(("heading", (int(level), text)))
        return self

    def text(self, text: str) -> Report:
        """A paragraph (the inline Markdown subset)."""
        self.blocks.append(("text", text))
        return self

    def note(self, text: str) -> Report:
        """A highlighted remark (simplifications, inconsistencies, warnings)."""
        self.blocks.append(("note", text))
        return self

    def bullets(self, items: Iterable[str]) -> Report:
        self.blocks.append(("bullets", list(items)))
        return self

    def code(self, text: str) -> Report:
        self.blocks.append(("code", text))
        return self

    def table(self, table, *, caption: str = "", digits: int | dict = 4, notes: Sequence[str] = ()) -> Report:
        """A :class:`Table`, a DataFrame, or (header, rows)."""
        if not isinstance(table, Table):
            if hasattr(table, "iterrows"):
                table = Table.from_frame(table, caption=caption, digits=digits, notes=notes)
            else:
                header, rows = table
                table = Table(list(header), [[fmt(c) for c in r] for r in rows], caption, list(notes))
        self.blocks.append(("table", table))
        return self

    def figure(self, path: str | os.PathLike, caption: str = "") -> Report:
        """A picture: ``path`` as any file argument (relative to the working directory, or
        absolute); the report links it relative to its own folder when written."""
        self.blocks.append(("figure", (os.path.abspath(path), caption)))
        return self

    def headings(self) -> list[str]:
        return [b[1][1] for b in self.blocks if b[0] == "heading"]

    def figures(self) -> list[str]:
        return [b[1][0] for b in self.blocks if b[0] == "figure"]

    # -- writing -------------------------------------------------------------------------------

    def _rel(self, path: str, root: Path) -> str:
        """The link to ``path`` from a report written into ``root``: relative to ``root`` (a browser
        resolves it against the page's folder, whatever the working directory was), so the folder
        can be moved or served as a whole. A URL path: ``/`` separators, and characters a URL
        cannot hold as they are (a space, ``#``, ``%``, ``?``, non-ASCII) percent-encoded."""
        try:
            rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root)).replace(os.sep, "/")
        except ValueError:  # another drive (Windows): only an absolute link can reach it
            return Path(os.path.abspath(path)).as_uri()
        return quote(rel, safe="/")

    def to_markdown(self, root: Path | None = None) -> str:
        root = root or Path.cwd()
        out = [f"# {self.title}", ""]
        for kind, payload in self.blocks:
            if kind == "heading":
                level, text = payload
                out += ["#" * level + " " + text, ""]
            elif kind == "text":
                out += [payload, ""]
            elif kind == "note":
                out += ["> **Note.** " + payload.replace("\n", "\n> "), ""]
            elif kind == "bullets":
                out += [f"- {item}" for item in payload] + [""]
            elif kind == "code":
                out += ["```", payload.rstrip("\n"), "```", ""]
            elif kind == "table":
                t: Table = payload
                if t.caption:
                    out += [f"**{t.caption}**", ""]
                out.append("| " + " | ".join(_md_cell(h) for h in t.header) + " |")
                out.append("|" + "|".join("---" for _ in t.header) + "|")
                for r in t.rows:
                    out.append("| " + " | ".join(_md_cell(c) for c in r) + " |")
                out.append("")
                for n in t.notes:
                    out += [_md_plain(n), ""]
            elif kind == "figure":
                path, caption = payload
                out += [f"![{_md_plain(caption)}]({self._rel(path, root)})", ""]
                if caption:
                    out += [_md_plain(caption), ""]
        return "\n".join(out).rstrip() + "\n"

    def to_html(self, root: Path | None = None) -> str:
        root = root or Path.cwd()
        body = [f"<h1>{_inline_html(self.title)}</h1>"]
        for kind, payload in self.blocks:
            if kind == "heading":
                level, text = payload
                anchor = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
                body.append(f'<h{level} id="{anchor}">{_inline_html(text)}</h{level}>')
            elif kind == "text":
                body.append(f"<p>{_inline_html(payload)}</p>")
            elif kind == "note":
                body.append(f'<p class="note"><strong>Note.</strong> {_inline_html(payload)}</p>')
            elif kind == "bullets":
                body.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in payload) + "</ul>")
            elif kind == "code":
                body.append(f"<pre>{html.escape(payload)}</pre>")
            elif kind == "table":
                t: Table = payload
                rows = ["<table>"]
                if t.caption:
                    rows.append(f"<caption>{_inline_html(t.caption)}</caption>")
                rows.append("<tr>" + "".join(f"<th>{_inline_html(h)}</th>" for h in t.header) + "</tr>")
                for r in t.rows:
                    rows.append("<tr>" + "".join(f"<td>{_inline_html(str(c))}</td>" for c in r) + "</tr>")
                rows.append("</table>")
                body.append("\n".join(rows))
                for n in t.notes:
                    body.append(f'<p class="tnote">{_inline_html(n)}</p>')
            elif kind == "figure":
                path, caption = payload
                src = html.escape(self._rel(path, root), quote=True)
                cap = f"<figcaption>{_inline_html(caption)}</figcaption>" if caption else ""
                body.append(
                    f'<figure><img src="{src}" alt="{html.escape(caption, quote=True)}">{cap}</figure>'
                )
        return (
            '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body)
            + "\n</body></html>\n"
        )

    def write(self, out_dir: str | os.PathLike, stem: str = "report") -> tuple[Path, Path]:
        """Write ``<stem>.md`` and ``<stem>.html`` into ``out_dir`` (atomically each)."""
        from warpdem.io.records import write_atomically

        root = Path(out_dir)
        root.mkdir(parents=True, exist_ok=True)
        paths = []
        for suffix, text in ((".md", self.to_markdown(root)), (".html", self.to_html(root))):
            paths.append(write_atomically(root / f"{stem}{suffix}", text))
        return paths[0], paths[1]
