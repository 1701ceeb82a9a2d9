"""Class names typed or said by the person: validation, and safe directory names."""

from __future__ import annotations

import hashlib
import re
import unicodedata

MAX_CLASS_NAME_LEN = 40  # characters; longer names are almost surely a mis-typed sentence (our choice)
_ALLOWED = re.compile(r"^[\w][\w \-']*$", re.UNICODE)


class ClassNameError(ValueError):
    """The class name cannot be used; the message says why and what to do."""


def validate_class_name(raw) -> str:
    """Return the normalised class name (trimmed, inner spaces collapsed, lower case) or raise."""
    if raw is None:
        raise ClassNameError("no class name was given: please type or say the object's name")
    if not isinstance(raw, str):
        raise ClassNameError(f"the class name must be text, got {type(raw).__name__}")
    name = unicodedata.normalize("NFC", raw).strip()
    name = re.sub(r"\s+", " ", name).lower()
    if not name:
        raise ClassNameError("the class name is empty: please type or say the object's name")
    if len(name) > MAX_CLASS_NAME_LEN:
        raise ClassNameError(
            f"the class name is {len(name)} characters long; use at most "
            f"{MAX_CLASS_NAME_LEN} (a short noun such as 'mug')"
        )
    if any(c in name for c in "/\\") or name in (".", "..") or "\x00" in name:
        raise ClassNameError(
            f"the class name {raw!r} contains a path separator; use letters, digits, spaces, '-' or '_'"
        )
    if any(unicodedata.category(c).startswith("C") for c in name):
        raise ClassNameError(
            f"the class name {raw!r} contains control characters; use letters, digits, spaces, '-' or '_'"
        )
    if not _ALLOWED.match(name):
        raise ClassNameError(
            f"the class name {raw!r} has characters other than letters, digits, "
            "spaces, '-', '_' and \"'\"; please rename it"
        )
    if name.replace("_", "").replace("-", "").replace(" ", "").replace("'", "").isdigit():
        raise ClassNameError(f"the class name {raw!r} is only a number; please use a word")
    return name


def safe_dirname(name: str) -> str:
    """A file-system-safe, collision-free directory name for a (validated) class name.

    ASCII letters, digits, '-' and '_' are kept; anything else becomes '_' and a short hash of the
    original name is appended, so two names never share a directory.
    """
    slug = re.sub(r"[^a-z0-9_-]", "_", name.lower())
    if slug != name:
        slug = f"{slug}-{hashlib.sha1(name.encode('utf-8')).hexdigest()[:6]}"
    return slug
