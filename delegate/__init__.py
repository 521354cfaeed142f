"""The Hydra-style render delegate side: scene sync from USD into the plain
`lightspeed.bake.scene.Scene` snapshot (DESIGN.md section 3.1), and later change
tracking, render passes and AOVs (section 3.7)."""
