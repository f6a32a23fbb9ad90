"""User settings: one PropertyGroup on the scene (`scene.lightcuts`), mapped onto the core's
RenderSettings. The command line's --set name=value addresses these same properties."""

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, PointerProperty

from .core.render import RenderSettings


class LightcutsSceneSettings(bpy.types.PropertyGroup):
    integrator: EnumProperty(
        name="Integrator",
        description="How direct light is summed",
        items=[("LIGHTCUTS", "Lightcuts", "Clusters of lights with a bounded error: a few "
                "hundred shadow rays per pixel for any number of lights"),
               ("EXACT", "Exact", "Every light at every shading point, with shadows: the "
                "reference (slow with many lights)")],
        default="LIGHTCUTS",
    )
    epsilon: FloatProperty(
        name="Error Bound", description="Refine a pixel's cut until every cluster's error bound "
        "is below this fraction of the pixel's estimate (the paper's 2%: Weber's law)",
        default=0.02, min=0.0, max=1.0, soft_max=0.2, precision=3, subtype="FACTOR")
    max_cut: IntProperty(
        name="Max Cut", description="Largest number of clusters per pixel (0: no limit)",
        default=1000, min=0)
    heatmap_scale: EnumProperty(
        name="Heatmap Scale", description="How the Cut Heatmap pass maps cut sizes to colours",
        items=[("LOG", "Log", "Logarithmic in the cut size"),
               ("LINEAR", "Linear", "Linear in the cut size")], default="LOG")
    seed: IntProperty(
        name="Seed", description="Seed of every random choice; same scene and seed give the "
        "same image, bit for bit", default=0, min=0)


# A plain function, not a method: a PropertyGroup with Python methods makes bpy 4.2 (module)
# crash at interpreter exit (measured).
def render_settings(props, render=None) -> RenderSettings:
    """scene.lightcuts (+ Blender's render threads setting) -> the core's RenderSettings."""
    threads = 0
    if render is not None and render.threads_mode == "FIXED":
        threads = render.threads
    return RenderSettings(integrator=props.integrator.lower(), epsilon=props.epsilon,
                          max_cut=props.max_cut, heatmap_scale=props.heatmap_scale.lower(),
                          seed=props.seed, threads=threads)


classes = (LightcutsSceneSettings,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.lightcuts = PointerProperty(type=LightcutsSceneSettings)


def unregister():
    del bpy.types.Scene.lightcuts
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
