"""User-facing errors of the engine.

Every mistake a user can make (in a recipe, a preset, a command-line override or an input
file) raises a subclass of :class:`UserError`. The command line turns it into one line
``error: <file>:<line>: node '<id>': <field>: <message>`` and exit code 2; anything else is an
internal fault (exit code 1).

One class per kind of mistake, so that callers and tests can tell them apart.
"""

from __future__ import annotations

import reprlib

QUOTE_CHARS = 200  # an error message quotes at most this much of any value
MESSAGE_CHARS = 1000  # and an error line's message is never longer than this
NAME_CHARS = 100  # the node and the field named before it

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 8
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = QUOTE_CHARS


def quote(value, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` cut to at most ``limit`` characters, without ever building the whole
    repr of a huge or deeply nested value."""
    text = _REPR.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def clip(text: str, limit: int = QUOTE_CHARS) -> str:
    """A piece of user text (a name, an override) cut to at most ``limit`` characters."""
    text = str(text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class UserError(Exception):
    """A mistake of the user's, reported as one line naming file, node and field."""

    kind = "error"

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 node: str | None = None, field: str | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.node = node
        self.field = field

    def located(self, *, file: str | None = None, line: int | None = None,
                node: str | None = None, field: str | None = None) -> "UserError":
        """Fill in the location parts that are still unknown; returns self."""
        if self.file is None:
            self.file = file
        if self.line is None:
            self.line = line
        if self.node is None:
            self.node = node
        if self.field is None:
            self.field = field
        return self

    def __str__(self) -> str:
        parts = []
        if self.file:
            file = clip(self.file)
            parts.append(f"{file}:{self.line}" if self.line else file)
        if self.node:
            parts.append(f"node '{clip(self.node, NAME_CHARS)}'")
        if self.field:
            parts.append(clip(self.field, NAME_CHARS))
        parts.append(clip(" ".join(self.message.split()), MESSAGE_CHARS))
        return ": ".join(parts)


class RecipeSyntaxError(UserError):
    """The recipe or preset file is not valid (safe) YAML, or has duplicate keys."""


class RecipeSchemaError(UserError):
    """The recipe's structure is wrong: missing sections, bad ids, wrong version."""


class UnknownNodeTypeError(UserError):
    """A node names a type that no declaration provides."""


class ParamError(UserError):
    """A parameter is unknown, of the wrong type or out of its range."""


class DanglingReferenceError(UserError):
    """A reference names a node or port that does not exist."""


class PortTypeError(UserError):
    """An output of one type is wired into an input of another type."""


class MissingInputError(UserError):
    """A required input port is not connected."""


class CycleError(UserError):
    """The node references form a cycle."""


class InputFileError(UserError):
    """An input file is missing, unreadable, corrupt or has the wrong shape."""


class InputDataError(UserError):
    """The data reaching a node cannot be used (sizes differ, empty mask, non-finite values)."""


class OutputError(UserError):
    """An output name leaves the output folder or its extension cannot hold the port's type."""


class PresetError(UserError):
    """A preset cannot be found or is malformed."""


class SettingError(UserError):
    """A command-line setting cannot be used: ``--out``, ``--report`` or ``--cache-dir`` names
    a file where a folder is needed, or a place that cannot be written."""


class OverrideError(UserError):
    """A ``--set`` override is malformed or names something that does not exist."""


def did_you_mean(name: str, candidates) -> str:
    """A ``" (did you mean 'x'?)"`` suffix for the closest candidate, or ``""``."""
    import difflib

    name = name if isinstance(name, str) else quote(name)
    if len(name) > 100:
        return ""
    close = difflib.get_close_matches(name, [str(c) for c in candidates], n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""
