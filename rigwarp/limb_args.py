"""Limb picks written as text: the ``--limbs`` items of the CLI and the ``limbs`` cell of a batch manifest.

Both the CLI (:mod:`rigwarp.cli`) and the batch runner (:mod:`rigwarp.batch`) read picks this way, so
the parsing sits below both of them. The words (limb, end node, pick, label) are those of :mod:`rigwarp.types`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from .errors import InputError

__all__ = ["parse_limbs", "parse_limbs_cell"]


def parse_limbs(items: list[str] | None) -> dict[str, int | tuple[float, float, float]]:
    """Parse ``limb=ID`` or ``limb=X,Y,Z`` items of ``--limbs`` into picks.

    Returns:
        Limb -> end-node id (int) or point [mesh units] (three floats), the picks
        :func:`rigwarp.limb_picks.resolve_limb_nodes` takes; the limb names are checked there.

    Raises:
        InputError: For an item that is neither form, quoting it.
    """
    limbs: dict[str, int | tuple[float, float, float]] = {}
    for item in items or []:
        tag, sep, value = item.partition("=")
        if not sep or not value:
            raise InputError(f"--limbs {item!r}: write tag=ID or tag=X,Y,Z, e.g. head=12 left_hand=0.4,1.1,0")
        tag = tag.strip()
        try:
            parts = [float(v) for v in value.split(",")]
        except ValueError:
            raise InputError(f"--limbs {item!r}: {value!r} is not an id or x,y,z numbers") from None
        if len(parts) == 1 and parts[0].is_integer() and "." not in value:
            limbs[tag] = int(parts[0])
        elif len(parts) == 3:
            limbs[tag] = (parts[0], parts[1], parts[2])
        else:
            raise InputError(f"--limbs {item!r}: give one end-node id or three coordinates x,y,z")
    return limbs


def parse_limbs_cell(value, where: str) -> dict[str, int | tuple[float, float, float]] | None:
    """Parse a batch manifest's ``limbs`` cell: empty, a JSON object, or ``tag=value`` items separated by ``;``.

    Args:
        value: The cell (text from CSV, or a JSON value).
        where: The row, for messages (``"manifest.csv row 3"``).

    Returns:
        Limb -> pick, as :func:`parse_limbs` gives; ``None`` for an empty cell.

    Raises:
        InputError: Naming ``where`` and the bad item.
    """
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    if isinstance(value, str) and value.strip().startswith("{"):
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise InputError(f"{where}: limbs {value!r} is not a JSON object ({exc.msg})") from None
    if isinstance(value, Mapping):
        limbs: dict[str, int | tuple[float, float, float]] = {}
        for tag, pick in value.items():
            if isinstance(pick, bool) or not isinstance(pick, (int, float, list, tuple)):
                raise InputError(f"{where}: limb {tag!r} must be an end-node id or [x, y, z], got {pick!r}")
            if isinstance(pick, (list, tuple)):
                if len(pick) != 3 or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in pick):
                    raise InputError(f"{where}: limb {tag!r} must be an end-node id or [x, y, z], got {pick!r}")
                limbs[str(tag)] = (float(pick[0]), float(pick[1]), float(pick[2]))
            elif float(pick).is_integer():
                limbs[str(tag)] = int(pick)
            else:
                raise InputError(f"{where}: limb {tag!r} must be an integer end-node id or [x, y, z], got {pick!r}")
        return limbs
    if not isinstance(value, str):
        raise InputError(f"{where}: limbs must be text like 'head=12;left_hand=0.4,1.1,0' or an object, got {value!r}")
    try:
        return parse_limbs([item.strip() for item in value.split(";") if item.strip()])
    except InputError as exc:
        raise InputError(f"{where}: {exc} (separate the items with ';')") from None
