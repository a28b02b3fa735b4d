"""A report page as a list of blocks (heading, paragraph, table, image, preformatted text),
written as Markdown or as self-contained HTML (inline CSS, relative image links, no scripts)."""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Image:
    path: str  # relative to the report directory, "/" separated
    alt: str


@dataclass(frozen=True)
class Preformatted:
    text: str


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: Sequence) -> str:
    """The report document as Markdown (GitHub tables, relative image links)."""
    out: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            out += ["#" * block.level + " " + block.text, ""]
        elif isinstance(block, Paragraph):
            out += [block.text, ""]
        elif isinstance(block, Table):
            if block.caption:
                out += [block.caption, ""]
            out.append("| " + " | ".join(_md_cell(h) for h in block.headers) + " |")
            out.append("|" + "|".join("---" for _ in block.headers) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows]
            out.append("")
        elif isinstance(block, Image):
            out += [f"![{block.alt}]({block.path})", ""]
        elif isinstance(block, Preformatted):
            out += ["```", block.text, "```", ""]
        else:
            raise TypeError(f"unknown block {block!r}")
    return "\n".join(out)


_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1300px; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { border-bottom: 2px solid #444; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #bbb; padding-bottom: .15em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f0f0f0; }
td:first-child, td:nth-child(2), th:first-child, th:nth-child(2) { text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
caption { caption-side: top; text-align: left; font-style: italic; padding-bottom: .3em; }
img { max-width: 100%; border: 1px solid #ddd; margin: .3em 0 1em; }
pre { background: #fff3f3; border: 1px solid #e0b0b0; padding: .6em; white-space: pre-wrap; }
p.summary { background: #f4f8ff; border-left: 4px solid #4a7bd0; padding: .6em 1em; }
"""


def to_html(blocks: Sequence, *, title: str) -> str:
    """The report document as one self-contained HTML page (inline CSS, no scripts)."""
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
    ]
    for block in blocks:
        if isinstance(block, Heading):
            out.append(f"<h{block.level}>{e(block.text)}</h{block.level}>")
        elif isinstance(block, Paragraph):
            css = ' class="summary"' if block.text.startswith("Summary:") else ""
            out.append(f"<p{css}>{e(block.text)}</p>")
        elif isinstance(block, Table):
            out.append("<table>")
            if block.caption:
                out.append(f"<caption>{e(block.caption)}</caption>")
            out.append("<tr>" + "".join(f"<th>{e(h)}</th>" for h in block.headers) + "</tr>")
            for row in block.rows:
                out.append("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>")
            out.append("</table>")
        elif isinstance(block, Image):
            out.append(f'<img src="{e(block.path)}" alt="{e(block.alt)}" loading="lazy">')
        elif isinstance(block, Preformatted):
            out.append(f"<pre>{e(block.text)}</pre>")
        else:
            raise TypeError(f"unknown block {block!r}")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def linked_paths(document_text: str) -> list[str]:
    """Relative paths an index.md or index.html links to (image and anchor targets)."""

    md = re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", document_text)
    tags = re.findall(r'(?:src|href)="([^"]+)"', document_text)
    return [html.unescape(p) for p in md + tags if "://" not in p and not p.startswith("#")]
