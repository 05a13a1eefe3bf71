"""``report.md``: the report's blocks as Markdown; figures are linked by their path relative to it."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from .document import Block, Bullets, Heading, Paragraph
from .figures import FigureFile
from .tables import Table


def render_markdown(blocks: Sequence[Block], out_dir: Path) -> str:
    parts: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            parts.append("#" * block.level + " " + block.text)
        elif isinstance(block, Paragraph):
            parts.append(block.text)
        elif isinstance(block, Bullets):
            parts.append("\n".join(f"- {item}" for item in block.items))
        elif isinstance(block, Table):
            parts.append(block.markdown())
        elif isinstance(block, FigureFile):
            rel = Path(os.path.relpath(block.path, out_dir)).as_posix()
            parts.append(f"![{block.title}]({rel})\n\n*{block.title}.* {block.caption}")
    return "\n\n".join(parts) + "\n"
