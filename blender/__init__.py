"""reliefgraph for Blender: bas-reliefs of the active object, as the 3D view shows it.

A Blender extension (Blender 4.2 and later). It adds a Relief tab to the 3D view's sidebar and
the operators ``relief.make``, ``relief.cancel``, ``relief.studio`` and ``relief.stop_studio``;
the engine itself runs as the ``relief`` command, outside Blender's Python (docs/blender.md).

The modules that need ``bpy`` are imported by :func:`register`, so that the pure ones
(:mod:`.controls`, :mod:`.view`, :mod:`.recipe`, :mod:`.engine`) import anywhere.
"""

from __future__ import annotations

_MODULES = ("props", "operators", "panel")


def _modules():
    import importlib

    return [importlib.import_module(f"{__package__}.{name}") for name in _MODULES]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()
