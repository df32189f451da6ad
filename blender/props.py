"""The settings: ``scene.relief`` (the recipe, the preset and the controls) and the add-on's
preferences (``relief_path``, the engine's executable).

The controls' properties are made from :data:`.controls.CONTROLS`, so their ranges and
tooltips are the node declarations'. Choosing a preset sets the controls it names.
"""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from . import controls

PACKAGE = __package__


def _apply_preset(self, context):
    if self.preset == "NONE":
        return
    for name, value in controls.PRESETS[self.preset][1].items():
        setattr(self, name, value)


def _property(c: controls.Control):
    if c.kind == "choice":
        return EnumProperty(name=c.label, description=c.doc, default=c.default,
                            items=[(v, v, "") for v in c.choices])
    kw = {"name": c.label, "description": c.doc, "default": c.default}
    if c.low is not None:
        kw["min"] = c.low
    if c.le is not None:
        kw["max"] = c.le
    if c.soft:
        kw["soft_min"], kw["soft_max"] = c.soft
    if c.kind == "int":
        return IntProperty(**kw)
    return FloatProperty(precision=3, step=1, **kw)


def _settings_class():
    annotations = {
        "recipe": StringProperty(
            name="Recipe", subtype="FILE_PATH", default="",
            description="a recipe of your own with the node ids of graphs/from_model.yaml "
                        "(empty: the add-on's own recipe)"),
        "preset": EnumProperty(
            name="Preset", default="NONE", update=_apply_preset,
            description="a style preset: sets the controls it names",
            items=[("NONE", "None", "leave the controls as they are")]
            + [(name, name, doc) for name, (doc, _) in controls.PRESETS.items()]),
    }
    for c in controls.CONTROLS:
        annotations[c.name] = _property(c)
    return type("ReliefSettings", (bpy.types.PropertyGroup,), {"__annotations__": annotations})


ReliefSettings = _settings_class()


class ReliefPreferences(bpy.types.AddonPreferences):
    bl_idname = PACKAGE

    relief_path: StringProperty(
        name="relief executable", subtype="FILE_PATH", default="",
        description="the relief command (empty: relief on PATH, else .venv/bin/relief next to "
                    "the recipe or the blend file, or in a folder above)")

    def draw(self, context):
        self.layout.prop(self, "relief_path")


def preferences(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(PACKAGE)
    return addon.preferences if addon is not None else None


def values(settings) -> dict:
    """The controls' values of ``scene.relief``, by control name."""
    out = {}
    for c in controls.CONTROLS:
        v = getattr(settings, c.name)
        out[c.name] = controls.shortest_float32(v) if c.kind == "float" else v
    return out


CLASSES = (ReliefSettings, ReliefPreferences)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.relief = bpy.props.PointerProperty(type=ReliefSettings)


def unregister():
    del bpy.types.Scene.relief
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
