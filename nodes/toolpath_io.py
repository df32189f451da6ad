"""Program files: the ``toolpath`` type's writers, ``.nc``, ``.gcode``, ``.ngc`` and ``.tap``.

Registered with :func:`graph.registry.writer` (the engine picks one by an output's type and
extension). A ``toolpath`` value is the program's text already (:mod:`graph.types`): the node
that makes it chose what it says (the ``toolpath`` node writes the subset of G-code of
:mod:`nodes.carve.gcode`), so every extension writes the same bytes, the text's ASCII as it is,
lines ending in ``\\n``. The four names are those machine controllers and their senders look
for (GRBL senders, LinuxCNC, Mach3).

``meta`` (the recipe, the node's key) is not embedded: a program's every line is read by the
machine, and comments are not in the subset the node writes.
"""

from __future__ import annotations

from graph.registry import writer

EXTENSIONS = ("nc", "gcode", "ngc", "tap")


@writer("toolpath", *EXTENSIONS, doc="the program's text as it is (ASCII, one instruction a "
        "line)")
def write_toolpath(path, text, meta):
    with open(path, "wb") as fh:
        fh.write(text.encode("ascii"))
