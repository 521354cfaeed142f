"""Every USD Working Group test stage renders with the reference renderer.

Externally authored stages (references, sublayers, encapsulated relationships,
texture transforms, mesh and primitive schema tests) render without error and
without a NaN/Inf reaching a pixel.  Camera-less stages get the same session
camera the sync tests author; stages without lights get a dome light on the
session layer so there is something to see.  Skipped with a reason when the
assets are absent (a user's clone has none).
"""
from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdLux

from lightspeed.bake.reference_render import ReferenceSettings, render_reference
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics

from test_usd_wg_stages_sync import (SESSION_CAMERA, STAGES, add_session_camera, has_camera,
                                     has_gprims, require_assets, stage_ids)


@pytest.mark.parametrize("stage_path", STAGES or [None], ids=stage_ids())
def test_usd_wg_stage_renders_finite_pixels(stage_path):
    require_assets(stage_path)
    stage = Usd.Stage.Open(str(stage_path))
    if not has_gprims(stage):
        pytest.skip(f"{stage_path.name} has no gprims (its sync test checks the error)")
    camera = None
    if not has_camera(stage):
        add_session_camera(stage)
        camera = SESSION_CAMERA
    if not any(p.HasAPI(UsdLux.LightAPI) for p in stage.Traverse()):
        with Usd.EditContext(stage, stage.GetSessionLayer()):
            UsdLux.DomeLight.Define(stage, "/__SessionDome").CreateIntensityAttr(1.0)
    diagnostics = Diagnostics()
    scene = sync_stage(stage, camera_path=camera, resolution=(24, 16), motion_samples=1,
                       diagnostics=diagnostics)
    result = render_reference(scene, ReferenceSettings(samples=1, light_samples=1), diagnostics)
    assert np.isfinite(result.beauty).all()
    assert not diagnostics.by_category("non-finite"), diagnostics.by_category("non-finite")
    assert result.beauty.shape == (16, 24, 4)
    # Coverage is not asserted: some stages are legitimately empty in view
    # (single-sided cards seen from behind, a 1-unit cube a kilometre away).
