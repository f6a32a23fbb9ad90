"""Operators: the render report of the last render, as a Text block and on the console."""

import json

import bpy

from . import session

REPORT_TEXT = "Lightcuts Report"


class LIGHTCUTS_OT_render_report(bpy.types.Operator):
    """Put the last Lightcuts render's report (lights, VPLs, cut sizes, shadow rays, time per
    stage, warnings, settings) into the Text block "Lightcuts Report" and print it"""

    bl_idname = "lightcuts.render_report"
    bl_label = "Render Report"

    def execute(self, context):
        report = session.last_report()
        if report is None:
            self.report({"WARNING"}, "No Lightcuts render yet")
            return {"CANCELLED"}
        body = json.dumps(report, indent=2)
        text = bpy.data.texts.get(REPORT_TEXT) or bpy.data.texts.new(REPORT_TEXT)
        text.from_string(body)
        print(body)
        self.report({"INFO"}, f"Lightcuts: report in the Text block '{REPORT_TEXT}'")
        return {"FINISHED"}


classes = (LIGHTCUTS_OT_render_report,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
