"""Reading scene files: TOML, and JSON (a scene written as JSON, or a run's results.json, whose
resolved ``scene`` reruns the run); every problem is one ``InputError`` line naming the file."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from .._errors import InputError


def read_toml(path: str | os.PathLike, what: str = "scene") -> dict:
    """Parse a TOML file.

    Args:
        path: the file.
        what: what the message calls it (``"scene"``, ``"calibration"``, ...).

    Returns:
        The parsed tables.

    Raises:
        InputError: one line naming the file, when it is missing or unreadable, not UTF-8, not
            valid TOML, nested too deeply or holds an integer too long to read.
    """
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as err:
        raise InputError(f"{p}: cannot read {what} file ({err.strerror or err})") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise InputError(f"{p}: not a UTF-8 text file (byte {err.start})") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{p}: invalid TOML: {err}") from None
    except RecursionError:  # arrays or inline tables nested deeper than Python's recursion limit
        raise InputError(f"{p}: invalid {what} file: arrays or tables nested too deeply") from None
    except ValueError as err:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(f"{p}: invalid {what} file: {str(err).split(';')[0]}") from None


def read_json_scene(path: str | os.PathLike) -> dict:
    """The scene of a JSON file at ``path``: a run's results.json (its resolved ``scene``) or a
    scene written as JSON.

    Raises:
        InputError: one line naming the file, when it is unreadable, not UTF-8 or not valid JSON.
    """
    import json

    p = Path(path)
    try:
        data = json.loads(p.read_bytes().decode("utf-8"))
    except OSError as err:
        raise InputError(f"{p}: cannot read scene file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{p}: not a UTF-8 text file (byte {err.start})") from None
    except json.JSONDecodeError as err:
        raise InputError(f"{p}: invalid JSON: {err}") from None
    except RecursionError:
        raise InputError(f"{p}: invalid scene file: arrays or objects nested too deeply") from None
    except ValueError as err:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(f"{p}: invalid scene file: {str(err).split(';')[0]}") from None
    if isinstance(data, dict) and "scene" in data and "n_cases" in data:
        data = data["scene"]  # a results.json: rerun its resolved scene
    return data
