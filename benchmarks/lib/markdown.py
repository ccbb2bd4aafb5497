"""Markdown for generated docs: numbers rounded the way a reader rounds, tables, and the
marker blocks that a generator may rewrite (everything outside them is hand-written)."""

from __future__ import annotations

import re
from decimal import ROUND_HALF_UP, Decimal


def num(x: float, digits: int = 2) -> str:
    """``x`` to ``digits`` decimals, halves up (380.5 -> 381, as a reader rounds; Python's
    format rounds halves to even), a minus sign for negatives."""
    q = Decimal(repr(float(x))).quantize(Decimal(1).scaleb(-digits), rounding=ROUND_HALF_UP)
    if q == 0:
        q = abs(q)
    return str(q).replace("-", "−")


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- generated: {re.escape(name)} -->\n)(.*?)(<!-- /generated: "
                      rf"{re.escape(name)} -->)", re.S)


def has_block(text: str, name: str) -> bool:
    return _pattern(name).search(text) is not None


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the lines between the ``name`` markers replaced by ``body``."""
    return _pattern(name).sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(3),
                              text, count=1)
