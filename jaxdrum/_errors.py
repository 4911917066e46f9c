"""Exceptions raised for bad input, before anything is compiled or written."""


class InputError(ValueError):
    """An input, scene or data file is out of range or malformed. Its message is one line that
    names the field (or file and line), the value and the valid range."""
