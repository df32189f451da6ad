"""The Relief tab of the 3D view's sidebar (N panel): recipe, preset, controls, buttons."""

from __future__ import annotations

import bpy

from . import controls, operators

LOOK = ("sigma_c", "beta", "gamma", "alpha", "lambda_")
MAKE = ("size", "width_mm", "depth_mm", "style", "plate", "simplify_mm")


class VIEW3D_PT_relief(bpy.types.Panel):
    bl_label = "Relief"
    bl_idname = "VIEW3D_PT_relief"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Relief"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.relief
        layout.prop(settings, "recipe")
        layout.prop(settings, "preset")
        for title, names in (("Look", LOOK), ("Size and solid", MAKE)):
            box = layout.box()
            box.label(text=title)
            col = box.column(align=True)
            for name in names:
                col.prop(settings, name, text=controls.BY_NAME[name].label)
        job = operators.State.job
        if job is None:
            layout.operator("relief.make", icon="MOD_DISPLACE")
            level, message = operators.last_result()
            if message:
                layout.label(text=message, icon="ERROR" if level == "ERROR" else "INFO")
        else:
            layout.label(text=job.run.status().replace(" (Esc cancels)", ""), icon="TIME")
            layout.operator("relief.cancel", icon="CANCEL")
        row = layout.row(align=True)
        row.operator("relief.studio", icon="URL")
        if operators.State.studio is not None:
            row.operator("relief.stop_studio", text="", icon="X")


CLASSES = (VIEW3D_PT_relief,)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
