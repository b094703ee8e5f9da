"""Viewing live: the Foxglove bridge (foxglove.py), the body as a 3-D scene (scene.py) and the
Foxglove layout shipped with the repository (layout.py)."""
