"""Error types that rigwarp raises for problems a user can fix.

Every error a user can cause (a bad file, a bad option, a mesh that cannot be rigged) is a
:class:`RigwarpError`; the command line prints its message on one line and exits non-zero.
Anything else is a bug in rigwarp and keeps its traceback.
"""

from __future__ import annotations

import numbers

__all__ = ["InputError", "RigwarpError", "SkeletonError", "is_integer"]


class RigwarpError(Exception):
    """Base class of every error a user can fix; the message says what was wrong and what to try."""


class InputError(RigwarpError, ValueError):
    """A file or an argument is missing, malformed or out of range."""


class SkeletonError(RigwarpError):
    """The mesh's geometric skeleton cannot be used as asked (too few ends, bad limb picks...)."""


def is_integer(value: object) -> bool:
    """Whether ``value`` is an integer count: a Python or numpy integer, but not a ``bool``.

    The one form of the check every argument validation uses (``True`` is an ``int`` in Python, and
    ``padding=True`` is a mistake, not 1).
    """
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)
