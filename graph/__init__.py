"""The computation graph and its moderngl runtime (DESIGN.md section 3.6).

Empty until the preview-runtime issue: the final-frame path (reference
renderer) does not need it.
"""
