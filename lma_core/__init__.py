"""lma_core: simulation, learning and rally generation for LMA (Latent Motion Adjuster).

Flow (one way): presets -> sim -> train -> rally -> export. This package never imports bpy.
"""

__version__ = "0.1.0"
