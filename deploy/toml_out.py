"""A small TOML writer for the files fcoord writes itself (team copies, scenario files).

Handles what those documents hold: top-level scalars and arrays, tables of scalars and
inline tables, and arrays of tables.  (The standard library reads TOML but does not write
it.)  ``tomllib.loads(to_toml(doc))`` gives ``doc`` back for such documents.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any


def toml_value(v: Any) -> str:
    """One TOML value: booleans, numbers, strings, arrays, inline tables."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(doc: Mapping[str, Any], header: str = "") -> str:
    """``doc`` as TOML: scalars first, then ``[tables]``, then ``[[arrays of tables]]``."""
    lines = [f"# {header}"] if header else []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    arrays: list[tuple[str, list[Mapping[str, Any]]]] = []
    for key, value in doc.items():
        if isinstance(value, Mapping):
            tables.append((key, value))
        elif isinstance(value, list) and value and all(isinstance(x, Mapping) for x in value):
            arrays.append((key, value))
        else:
            lines.append(f"{key} = {toml_value(value)}")
    for key, table in tables:
        lines.append(f"\n[{key}]")
        lines += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in table.items()]
    for key, items in arrays:
        for item in items:
            lines.append(f"\n[[{key}]]")
            lines += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"
