"""Lightcuts for Blender: a render engine for scenes with many lights (Walter et al. 2005).

Registration lives here; everything Blender-specific is imported lazily inside register(), so the
bpy-free core (lightcuts_engine.core) imports without Blender.
"""

_modules = []


def register():
    if _modules:  # already registered: a second call is a no-op, not an error
        return
    from . import engine, operators, properties, ui

    import bpy

    properties.register()
    bpy.utils.register_class(engine.LightcutsRenderEngine)
    operators.register()
    ui.register()
    _modules[:] = [properties, engine, operators, ui]


def unregister():
    import bpy

    if not _modules:
        return
    properties, engine, operators, ui = _modules
    ui.unregister()
    operators.unregister()
    bpy.utils.unregister_class(engine.LightcutsRenderEngine)
    properties.unregister()
    _modules.clear()
