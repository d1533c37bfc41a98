"""Every numeric URDF attribute the dynamics read must parse, before Pinocchio reads the file.

urdfdom (the parser inside Pinocchio) reads a value that is not a number, such as
``iyy="O.83"`` (letter O), as 0 and only prints "not a valid double" to stderr: the arm's
M(q) changes silently. This module checks the attributes of the elements that enter
M(q), h(q, q̇) and the limits, and refuses the file naming the link or joint, the
attribute and the text:

- ``link/inertial``: ``origin`` xyz, rpy [m, rad]; ``mass`` value [kg]; ``inertia``
  ixx, ixy, ixz, iyy, iyz, izz [kg·m²];
- ``joint``: ``origin`` xyz, rpy; ``axis`` xyz; ``limit`` lower, upper [rad or m],
  effort [N·m or N], velocity [rad/s or m/s]; ``dynamics`` damping, friction.

A number is a finite decimal literal (``0.83``, ``-1e-3``, ``.5``, ``2.``); a vector is
three of them separated by whitespace. Absent attributes are left to urdfdom's defaults.
"""

from __future__ import annotations

import re

from lxml import etree

from .exceptions import URDFParseError

__all__ = ["check_numeric_attributes"]

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")

# element path below <link> or <joint> → {attribute: number of values (1 scalar, 3 vector)}
_LINK_ATTRIBUTES: dict[str, dict[str, int]] = {
    "inertial/origin": {"xyz": 3, "rpy": 3},
    "inertial/mass": {"value": 1},
    "inertial/inertia": {k: 1 for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")},
}
_JOINT_ATTRIBUTES: dict[str, dict[str, int]] = {
    "origin": {"xyz": 3, "rpy": 3},
    "axis": {"xyz": 3},
    "limit": {k: 1 for k in ("lower", "upper", "effort", "velocity")},
    "dynamics": {"damping": 1, "friction": 1},
}


def _bad_value(text: str, count: int) -> str | None:
    """Why ``text`` is not ``count`` numbers (None when it is)."""
    parts = text.split()
    if len(parts) != count:
        return f"{len(parts)} value(s) where {count} {'are' if count > 1 else 'is'} expected"
    for part in parts:
        if not _NUMBER.fullmatch(part):
            return f"{part!r} is not a number"
        if abs(float(part)) == float("inf"):
            return f"{part!r} overflows a float"
    return None


def check_numeric_attributes(root: etree._Element, origin: str) -> None:
    """Raise :class:`URDFParseError` for the first numeric attribute of ``root`` that does not parse.

    Args:
        root: the parsed ``<robot>`` element.
        origin: the file's path (or "URDF string"), for the message.

    """
    for kind, table in (("link", _LINK_ATTRIBUTES), ("joint", _JOINT_ATTRIBUTES)):
        for element in root.findall(kind):
            name = element.get("name", "?")
            for sub, attributes in table.items():
                for child in element.findall(sub):
                    for attribute, count in attributes.items():
                        text = child.get(attribute)
                        if text is None:
                            continue
                        problem = _bad_value(text, count)
                        if problem is None:
                            continue
                        expected = "a number, e.g. 0.83" if count == 1 else "three numbers, e.g. \"0 0 1\""
                        tags = "".join(f"<{t}>" for t in sub.split("/"))
                        raise URDFParseError(
                            f"{origin}, line {child.sourceline}: {kind} {name!r} {tags} {attribute}={text!r}: "
                            f"{problem}; {expected} is expected (urdfdom would read it as 0 silently)"
                        )
