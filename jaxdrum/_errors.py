"""Exceptions raised for bad input, before anything is compiled or written, and the "did you mean"
hint that their messages share."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class InputError(ValueError):
    """An input, scene or data file is out of range or malformed. Its message is one line that
    names the field (or file and line), the value and the valid range.

    The message is kept to one line whatever it quotes: a control or line-separator character
    (a key written as ``"a\\nb"`` in TOML, a CSV cell) is shown as its escape (``\\n``)."""

    def __init__(self, message: object = "", *args: object) -> None:
        super().__init__(_one_line(str(message)), *args)


def _one_line(text: str) -> str:
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


def closest(
    name: str, options: Iterable[str], aliases: dict[str, str] | None = None, cutoff: float = 0.5
) -> str | None:
    """The option closest to ``name`` (difflib ratio >= ``cutoff``, else an option that ``name`` begins or
    is a word of), or None. ``aliases`` maps other accepted spellings to an option (``mu`` ->
    ``friction``); an exact or close alias points to its option, which difflib alone would not find."""
    options = list(options)
    name = str(name)
    if aliases:
        if name in aliases and aliases[name] in options:
            return aliases[name]
        close = difflib.get_close_matches(name, list(aliases), n=1, cutoff=0.8)
        if close and aliases[close[0]] in options:
            return aliases[close[0]]
    close = difflib.get_close_matches(name, options, n=1, cutoff=cutoff)
    if not close:  # a prefix or a word of a longer name: "viscosity" -> "granular_viscosity"
        close = [o for o in options if name and (o.startswith(name) or name in o.split("_"))][:1]
    return close[0] if close else None


def did_you_mean(name: str, options: Iterable[str], aliases: dict[str, str] | None = None, cutoff: float = 0.5) -> str:
    """``" (did you mean 'x'?)"`` for the ``closest`` of ``options`` to ``name``, or ``""``. The one
    "did you mean" hint of every message in jaxdrum and fitting."""
    close = closest(name, options, aliases, cutoff)
    return f" (did you mean {close!r}?)" if close else ""
