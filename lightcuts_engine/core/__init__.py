"""The bpy-free renderer: NumPy arrays in, NumPy arrays out.

Data path: Scene (scene.py) -> light sets (lightset.py) -> integrator (exact.py, ...) -> passes
(render.py). Nothing in this package may import bpy: tests, benchmarks and remote workers run it
without Blender.
"""
