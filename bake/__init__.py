"""Visibility, the reference (final-frame) renderer and the bake of the
deep and indirect framebuffers (docs/architecture.md sections 3.4-3.5)."""
