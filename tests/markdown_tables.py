"""Markdown tables as the tests read them: a table line with its cells' padding removed
(``|:-----|  x   |`` -> ``| :- | x |``), other lines as they are."""

from __future__ import annotations

import re


def flat_md(text: str) -> str:
    lines = []
    for line in text.splitlines():
        if line.startswith("|") and line.endswith("|"):
            cells = [c.strip() for c in line[1:-1].split("|")]
            cells = [re.sub(r"^:?-+:?$", "---", c) for c in cells]
            line = "| " + " | ".join(cells) + " |"
        lines.append(line)
    return "\n".join(lines) + ("\n" if text.endswith("\n") else "")
