"""What a running node may ask of the engine: progress display, warnings, limits."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Callable

DEFAULT_MAX_PIXELS = 100_000_000


class _NoProgress:
    def update(self, n: int = 1):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class Context:
    """Handed to node functions that take a ``ctx`` argument.

    ``progress(total, desc)`` returns a bar (``update(n)``, ``close()``, usable in ``with``) that
    is drawn on a terminal only, and never when the run is quiet. ``warn(msg)`` records a warning
    for the run's summary and report. ``max_pixels`` is the largest image a loader may decode.
    """

    node: str | None = None
    quiet: bool = False
    max_pixels: int = DEFAULT_MAX_PIXELS
    warnings: list = field(default_factory=list)
    on_warning: Callable[[str], None] | None = None

    def for_node(self, node_id: str) -> "Context":
        return Context(node=node_id, quiet=self.quiet, max_pixels=self.max_pixels,
                       warnings=self.warnings, on_warning=self.on_warning)

    def progress(self, total: int, desc: str = ""):
        if self.quiet or not sys.stderr.isatty():
            return _NoProgress()
        from tqdm import tqdm

        label = f"{self.node}: {desc}" if self.node and desc else (self.node or desc)
        return tqdm(total=total, desc=label, leave=False, file=sys.stderr, dynamic_ncols=True)

    def warn(self, message: str):
        text = f"node '{self.node}': {message}" if self.node else message
        self.warnings.append(text)
        if self.on_warning:
            self.on_warning(text)


def null_context() -> Context:
    """A quiet context for calling node functions directly (tests, notebooks)."""
    return Context(quiet=True)
