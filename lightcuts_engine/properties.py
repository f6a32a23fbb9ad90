"""User settings: one PropertyGroup on the scene (`scene.lightcuts`), mapped onto the core's
RenderSettings. The command line's --set name=value addresses these same properties."""

import bpy
from bpy.props import EnumProperty, IntProperty, PointerProperty

from .core.render import RenderSettings

class LightcutsSceneSettings(bpy.types.PropertyGroup):
    integrator: EnumProperty(
        name="Integrator",
        description="How direct light is summed",
        items=[("EXACT", "Exact", "Every light at every shading point, with shadows: the "
                "reference (slow with many lights)")],
        default="EXACT",
    )
    seed: IntProperty(
        name="Seed", description="Seed of every random choice; same scene and seed give the "
        "same image, bit for bit", default=0, min=0)


# A plain function, not a method: a PropertyGroup with Python methods makes bpy 4.2 (module)
# crash at interpreter exit (measured).
def render_settings(props) -> RenderSettings:
    """scene.lightcuts -> the core's RenderSettings."""
    return RenderSettings(integrator=props.integrator.lower(), seed=props.seed)

classes = (LightcutsSceneSettings,)

def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.lightcuts = PointerProperty(type=LightcutsSceneSettings)

def unregister():
    del bpy.types.Scene.lightcuts
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
