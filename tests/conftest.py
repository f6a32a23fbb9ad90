import sys
from pathlib import Path

# The add-on package is imported from the checkout, as Blender would load it.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
