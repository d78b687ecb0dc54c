"""Reading a rich screen back in tests: the cells of its tables."""

from __future__ import annotations

__all__ = ["table_rows"]


def table_rows(text: str) -> list[list[str]]:
    """The body rows of every table on a screen, as lists of stripped cells."""
    return [[c.strip() for c in ln.split("│")[1:-1]]
            for ln in text.splitlines() if ln.startswith("│") and ln.count("│") > 3]
