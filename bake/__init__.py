"""Visibility, the reference (final-frame) renderer and, later, the bake of the
deep and indirect framebuffers (DESIGN.md sections 3.4-3.5)."""
