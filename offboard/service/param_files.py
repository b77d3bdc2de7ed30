"""The service's parameters in the ground stations' own file formats, both ways.

* QGroundControl ``.params``: ``#`` comment lines, then one tab-separated line per parameter:
  ``Vehicle-Id  Component-Id  Name  Value  Type`` (Type = MAV_PARAM_TYPE: 9 REAL32, 6 INT32), as QGC's
  "Save to file" writes it; a file may hold other components' parameters (the autopilot's): only ours
  (component 191) are read.
* MAVProxy ``.parm`` (``param save`` / ``param load``): ``NAME VALUE`` per line, ``#`` comments.

Values are written as the shortest decimal that gives the same float32 (what travels on the wire).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from offboard.errors import UsageError
from offboard.link.mavlink import mavlink
from offboard.link.params import ParamTable, shortest_float32

__all__ = ["Format", "format_for", "read_param_file", "write_param_file"]

Format = Literal["qgc", "mavproxy"]
_TYPES = {"float": mavlink.MAV_PARAM_TYPE_REAL32, "int32": mavlink.MAV_PARAM_TYPE_INT32,
          "uint8": mavlink.MAV_PARAM_TYPE_UINT8}


def format_for(path: Path, given: str | None) -> Format:
    if given in ("qgc", "mavproxy"):
        return given  # type: ignore[return-value]
    if path.suffix == ".params":
        return "qgc"
    if path.suffix in (".parm", ".param"):
        return "mavproxy"
    raise UsageError(f"{path}: say --format qgc or mavproxy (or name it .params / .parm)")


def _text(value: float, kind: str) -> str:
    if kind != "float":
        return str(int(value))
    v = shortest_float32(value)
    return repr(int(v)) if v == int(v) and abs(v) < 1e15 else repr(v)


def write_param_file(table: ParamTable, path: Path, fmt: Format, *, sysid: int, compid: int, title: str) -> int:
    """Write every parameter of ``table``; the number written."""
    lines: list[str] = []
    if fmt == "qgc":
        lines += [f"# Onboard parameters for Vehicle {sysid}, component {compid}", "#",
                  f"# Stack: offboard ({title})", "#", "# Vehicle-Id Component-Id Name Value Type"]
        for n in table.names:
            kind = table.spec(n).kind
            lines.append(f"{sysid}\t{compid}\t{n}\t{_text(table[n], kind)}\t{_TYPES[kind]}")
    else:
        lines.append(f"# offboard parameters ({title}), component {compid}")
        lines += [f"{n:<16} {_text(table[n], table.spec(n).kind)}" for n in table.names]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return len(table.names)


def read_param_file(path: Path, fmt: Format, *, compid: int) -> dict[str, float]:
    """NAME → value for our component; a malformed line is an error naming the line."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot read it ({exc})") from None
    out: dict[str, float] = {}
    for i, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split("\t") if fmt == "qgc" else line.replace(",", " ").split()
        try:
            if fmt == "qgc":
                if len(parts) != 5:
                    raise ValueError("expected 5 tab-separated fields")
                if int(parts[1]) != compid:
                    continue  # another component's (the autopilot's)
                name, value = parts[2], float(parts[3])
            else:
                if len(parts) < 2:
                    raise ValueError("expected NAME VALUE")
                name, value = parts[0], float(parts[1])
        except ValueError as exc:
            raise UsageError(f"{path}:{i}: {exc}: {raw!r}") from None
        if not math.isfinite(value):
            raise UsageError(f"{path}:{i}: {name} = {parts[-2] if fmt == 'qgc' else parts[1]} is not finite")
        out[name] = value
    return out
