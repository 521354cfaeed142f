"""The Hydra-style render delegate side (docs/architecture.md sections 3.1 and 3.7):
scene sync from USD into the plain `lightspeed.bake.scene.Scene` snapshot;
dirty bits and the scene delegate interface (and its USD implementation on
`Usd.Notice`); the render delegate, render pass and AOV buffers; and the
preview session they drive."""
