"""``report.html``: the report's blocks as one self-contained HTML page.

Every figure is embedded as a base64 ``data:`` URI (PNG or GIF), tables are HTML tables and the
style sheet is inline, so the file can be mailed or archived alone: it references nothing outside.
"""

from __future__ import annotations

import base64
import html
import re
from typing import Sequence

from .document import Block, Bullets, Heading, Paragraph
from .figures import FigureFile
from .tables import Table

MIME = {".png": "image/png", ".gif": "image/gif"}

STYLE = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 1200px;
       padding: 0 1em; color: #222; line-height: 1.45; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
thead th { background: #f0f0f0; }
tbody th { font-weight: normal; background: #fafafa; }
.caption { font-size: 0.85em; color: #555; max-width: 1000px; }
.star { color: #b00; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85em; color: #555; }
code { background: #f4f4f4; padding: 0 3px; }
"""


def inline(text: str) -> str:
    """Markdown-lite to HTML: escape, then ``**bold**``, `` `code` ``, ``\\*``."""
    out = html.escape(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)
    return out.replace("\\*", "*")


def data_uri(figure: FigureFile) -> str:
    mime = MIME.get(figure.path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64," + base64.b64encode(figure.path.read_bytes()).decode("ascii")


def render_html(blocks: Sequence[Block], title: str) -> str:
    body: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            level = min(max(block.level, 1), 6)
            body.append(f"<h{level}>{inline(block.text)}</h{level}>")
        elif isinstance(block, Paragraph):
            body.append(f"<p>{inline(block.text)}</p>")
        elif isinstance(block, Bullets):
            body.append("<ul>" + "".join(f"<li>{inline(i)}</li>" for i in block.items) + "</ul>")
        elif isinstance(block, Table):
            body.append(block.html().replace("\\*", "*"))
        elif isinstance(block, FigureFile):
            body.append(f'<figure><img alt="{html.escape(block.title)}" src="{data_uri(block)}">'
                        f"<figcaption><b>{html.escape(block.title)}.</b> {html.escape(block.caption)}</figcaption>"
                        "</figure>")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
