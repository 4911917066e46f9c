"""Exceptions raised for bad input, before anything is compiled or written, and the "did you mean"
hint that their messages share."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class InputError(ValueError):
    """An input, scene or data file is out of range or malformed. Its message is one line that
    names the field (or file and line), the value and the valid range."""


def did_you_mean(name: str, options: Iterable[str], aliases: dict[str, str] | None = None) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``options`` to ``name``, or ``""``.

    ``aliases`` maps other accepted spellings to an option (``mu`` -> ``friction``); an exact or
    close alias points to its option, which difflib alone would not find.
    """
    options = list(options)
    if aliases:
        if name in aliases and aliases[name] in options:
            return f" (did you mean {aliases[name]!r}?)"
        close = difflib.get_close_matches(name, list(aliases), n=1, cutoff=0.8)
        if close and aliases[close[0]] in options:
            return f" (did you mean {aliases[close[0]]!r}?)"
    close = difflib.get_close_matches(name, options, n=1, cutoff=0.5)
    if not close:  # a prefix or a word of a longer name: "viscosity" -> "granular_viscosity"
        close = [o for o in options if name and (o.startswith(name) or name in o.split("_"))][:1]
    return f" (did you mean {close[0]!r}?)" if close else ""
