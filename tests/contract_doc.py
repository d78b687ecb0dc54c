"""Read the tables of docs/contract.md, so tests check the code against the contract."""

from __future__ import annotations

from functools import cache
from pathlib import Path

__all__ = ["json_keys", "missing_json_keys", "section_table"]

CONTRACT = Path(__file__).resolve().parent.parent / "docs" / "contract.md"


@cache
def _sections() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    current = None
    for line in CONTRACT.read_text().splitlines():
        if line.startswith("#"):
            current = line.lstrip("#").strip()
            out[current] = []
        elif current is not None:
            out[current].append(line)
    return out


def section_table(title: str) -> list[dict[str, str]]:
    """The first table under heading ``title``: one dict per row, keyed by the header.

    Cells lose surrounding backticks; ``\\|`` inside a cell is a literal bar.
    """
    rows = [ln for ln in _sections()[title] if ln.startswith("|")]
    if len(rows) < 2:
        raise KeyError(f"no table under {title!r} in {CONTRACT}")

    def cells(line: str) -> list[str]:
        parts = line.replace("\\|", "\0").strip().strip("|").split("|")
        return [p.replace("\0", "|").strip().strip("`") for p in parts]

    header = cells(rows[0])
    return [dict(zip(header, cells(r), strict=True)) for r in rows[2:]]


def json_keys(command: str) -> list[str]:
    """The JSON keys the contract promises for ``gcs COMMAND --json``."""
    for row in section_table("JSON output (`--json`)"):
        if row["command"] == command:
            return [k.strip() for k in row["keys"].split(",")]
    raise KeyError(f"the contract lists no JSON keys for {command!r}")


def missing_json_keys(obj: object, command: str) -> list[str]:
    """The contract's keys for ``command`` that ``obj`` (a command's JSON) lacks.

    ``a[].b`` needs every element of list ``a`` to have ``b`` (and at least one element).
    """
    missing = []
    for key in json_keys(command):
        if not _has(obj, key.split(".")):
            missing.append(key)
    return missing


def _has(obj: object, path: list[str]) -> bool:
    if not path:
        return True
    head, rest = path[0], path[1:]
    if head.endswith("[]"):
        items = obj.get(head[:-2]) if isinstance(obj, dict) else None
        return isinstance(items, list) and bool(items) and all(_has(i, rest) for i in items)
    return isinstance(obj, dict) and head in obj and _has(obj[head], rest)
