"""Find the line of a key in TOML text, for error messages (best effort).

``tomllib`` returns plain dicts without positions, so a semantic error (a wrong value at
``phases[2].manoeuvre``) is located by scanning the text: the k-th ``[[phases]]`` header, then
the ``[phases.sub]`` header or the ``key =`` line inside that element's region. Quoted keys,
dotted keys spanning tables and multi-line inline tables are not followed; the locator then
returns the line of the innermost container it found, or ``None``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

__all__ = ["format_key_path", "key_line"]

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?")


def format_key_path(path: Sequence[str | int]) -> str:
    """Render a key path as ``phases[2].breaks.every`` (array indices are 0-based)."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _header(line: str) -> tuple[bool, str] | None:
    """Return (is_array_of_tables, dotted name without spaces) if ``line`` is a table header."""
    match = _HEADER.match(line)
    if match is None or line.lstrip().startswith("#"):
        return None
    return match.group(1) == "[[", re.sub(r"\s*\.\s*", ".", match.group(2))


def _region_end(lines: list[str], start: int, dotted: str) -> int:
    """Index of the first header after ``start`` that is outside the table ``dotted``."""
    for j in range(start + 1, len(lines)):
        header = _header(lines[j])
        if header and (header[1] == dotted or not header[1].startswith(dotted + ".")):
            return j
    return len(lines)


def _own_lines_end(lines: list[str], start: int) -> int:
    """Index of the first header after ``start`` (the end of a table's own key lines)."""
    for j in range(start + 1, len(lines)):
        if _header(lines[j]):
            return j
    return len(lines)


def key_line(text: str, path: Sequence[str | int]) -> int | None:
    """Return the 1-based line that defines ``path`` in ``text`` (or its nearest container).

    Parameters
    ----------
    text : str
        The TOML document.
    path : sequence of str or int
        Keys and 0-based array indices, e.g. ``("phases", 2, "manoeuvre")``.
    """
    lines = text.splitlines()
    lo, hi = -1, len(lines)  # current region: header line lo (or -1: top level), up to hi
    found: int | None = None
    dotted: list[str] = []
    parts = list(path)
    i = 0
    while i < len(parts):
        part = parts[i]
        if isinstance(part, int):  # an index into an inline array: stay on the array's line
            i += 1
            continue
        dotted.append(part)
        name = ".".join(dotted)
        index = parts[i + 1] if i + 1 < len(parts) and isinstance(parts[i + 1], int) else None
        headers = [
            j for j in range(lo + 1, hi) if (h := _header(lines[j])) and h[1] == name
        ]
        if headers:
            if index is not None:
                if index >= len(headers):
                    return found
                lo = headers[index]
                i += 1
            else:
                lo = headers[0]
            hi = _region_end(lines, lo, name)
            found = lo + 1
            i += 1
            continue
        key = re.compile(rf"^\s*{re.escape(part)}\s*(=|\.)")
        for j in range(lo + 1, _own_lines_end(lines, lo)):
            if key.match(lines[j]):
                return j + 1  # keys of an inline table or array items: the same line
        return found
    return found
