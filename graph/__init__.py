"""The computation graph and its moderngl runtime (DESIGN.md section 3.6).

The preview of a baked shot, read in this order: `preview_inputs.py` (what
the graph is given - deep-framebuffer blocks, the IFB, lights, shadow
casters - as plain arrays and generated shaders; graph/ never imports
bake/), `refinement.py` (the progressive levels), `nodes.py` (the passes:
shade, sum, resolve), `shadow_maps.py`, `display_transform.py` (OCIO on the
GPU), `preview_graph.py` (the runtime: light cache, dirty tracking,
progressive rendering) and `gl_context.py` (headless EGL or a host's
context).
"""
