"""A physically based benchmark world: procedural tomato and cherry plants in a greenhouse row, rendered by
Blender's Cycles path tracer on the CPU (``bpy``: ``pip install -e '.[worlds]'``), with the truth to score the
whole chain against. Nothing in it comes from ``tomato_nerf.synth``'s plants or renderer; only the scene folder's
layout is shared, so every benchmark reads either world.
"""
