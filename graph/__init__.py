"""The computation graph and its moderngl runtime (docs/architecture.md section 3.6).

The preview of a baked shot, read in this order: `preview_inputs.py` (what
the graph is given - deep-framebuffer blocks, the IFB, lights, shadow
casters - as plain arrays and generated shaders; graph/ never imports
bake/), `refinement.py` (the progressive levels), `nodes.py` (the passes:
shade, sum, resolve), `shadow_maps.py` (the maps and the visibility pass),
`display_transform.py` (OCIO on the GPU), `preview_graph.py` (the runtime:
light cache, dirty tracking, progressive rendering), `gl_context.py`
(headless EGL or a host's context, Mesa's shader cache), `program_log.py`
(what compiling the programs cost) and `program_warmer.py` (compiling them
on a second core).
"""
