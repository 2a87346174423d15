"""Typo hints for input files: the nearest known key to an unknown one (difflib)."""
from __future__ import annotations

import difflib
from typing import Iterable


def nearest(key: str, candidates: Iterable[str]) -> str | None:
    """The candidate closest to `key` (difflib ratio at least 0.6), or None."""
    matches = difflib.get_close_matches(key, list(candidates), n=1, cutoff=0.6)
    return matches[0] if matches else None


def did_you_mean(key: str, candidates: Iterable[str]) -> str:
    """' (did you mean NAME?)' for the nearest candidate, or ''."""
    match = nearest(key, candidates)
    return f" (did you mean {match}?)" if match else ""


def typo_of(missing: str, present: Iterable[str]) -> str:
    """For a missing required key: "; found 'PRESENT' (did you mean MISSING?)" when a
    present, unread key is close to it, or ''."""
    match = nearest(missing, present)
    return f"; found {match!r} (did you mean {missing}?)" if match else ""


def shown(value: object, limit: int = 60) -> str:
    """repr(value), shortened for an error message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
