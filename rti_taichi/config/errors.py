"""The configuration's one error type, and the bounded display of user values in it.

User errors raise :class:`ConfigError`, which names the key; the CLI turns it into one
line and exit code 2.  A message shows a user value through :func:`_shown`, so no
message is long, whatever the input.
"""
from __future__ import annotations

import reprlib
from typing import Any


class ConfigError(ValueError):
    """A user error in the configuration: ``key`` names the offending key."""

    def __init__(self, key: str, message: str):
        self.key = key
        # an unknown key is user text: shown bounded and on one line, like a value
        plain = isinstance(key, str) and key.isprintable() and len(key) <= _MAX_KEY_SHOWN
        shown = key if plain else _shown(key)
        super().__init__(f"{shown}: {message}" if key else message)


# Every message that shows a user value shows it through _shown: a value may be a
# megabyte string or a list of thousands, and the CLI prints an error as one line.
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 40     # characters of a string / of any other repr
_REPR.maxlong = 40                        # digits of an integer
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4   # items shown
_REPR.maxlevel = 3                        # nesting shown
_MAX_SHOWN = 120                          # characters of a shown value, in all
_MAX_KEY_SHOWN = 80                       # a dotted key longer than this is user text


def _clip(text: str, limit: int = 2 * _MAX_SHOWN) -> str:
    """``text`` on one line of at most ``limit`` characters (a library's message may
    quote user text too)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _shown(value: Any) -> str:
    """A bounded repr of a user value for a message: at most _MAX_SHOWN characters."""
    try:
        text = _REPR.repr(value)
    except ValueError:  # an int past sys.get_int_max_str_digits() has no decimal repr
        return f"<an integer of {value.bit_length()} bits>" if isinstance(value, int) \
            else f"<a {type(value).__name__}>"
    return text if len(text) <= _MAX_SHOWN else text[: _MAX_SHOWN - 3] + "..."
