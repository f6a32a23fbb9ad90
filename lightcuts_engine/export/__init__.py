"""bpy -> core scene arrays. One converter per kind of thing; `export_scene` strings them together.

Only what the render can see or be lit by is exported; every approximation is collected as a
one-line warning that names the data-block and what was approximated.
"""

from .scene import ExportError, export_scene  # noqa: F401
