"""A reader racing a writer gets the bake it asked for or a clear answer
(bake/bake_assets.py `load_fresh_bake`).

Two processes share one shot's bake: a writer re-bakes it continually,
alternating between two versions of the stage (a mesh moved and moved back),
while this process opens the bake for one version or the other.  Every bake
an open returns must be the bake of the version it was opened for - its
input hashes those of that version and its deep framebuffer that version's -
and every open that returns none must say why (stale: the other version is
on disk; or being re-written).  Nothing else may happen: no bake of the
other version, no raw `FileNotFoundError`, no other exception.
"""
from __future__ import annotations

import pickle
import subprocess
import sys
import time

import numpy as np
from pxr import Gf, Usd, UsdGeom

from lightspeed.bake.bake_assets import bake_layer_path, load_fresh_bake, write_bake
from lightspeed.bake.bake_pipeline import bake_shot
from lightspeed.bake.input_hashes import scene_input_hashes
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.delegate.scene_sync import sync_stage

from bake_scenes import oracle_shot

RACE_SECONDS = 6.0
SETTINGS = BakeSettings(samples=1)

WRITER = """
import pickle, sys, time
from lightspeed.bake.bake_assets import write_bake
with open(sys.argv[1], "rb") as f:
    versions = pickle.load(f)
deadline = time.monotonic() + float(sys.argv[2])
writes = 0
while time.monotonic() < deadline:
    write_bake(versions[writes % 2])
    writes += 1
print(writes)
"""


def bake_of(stage_path: str, stage: Usd.Stage):
    scene = sync_stage(stage)
    bake, _ = bake_shot(scene, SETTINGS)
    bake.input_hashes = scene_input_hashes(scene, SETTINGS)
    return bake


def test_every_bake_a_racing_reader_opens_is_the_version_it_asked_for(tmp_path):
    path = str(oracle_shot(tmp_path, resolution=(8, 6)))
    stage = Usd.Stage.Open(path)
    first = bake_of(path, stage)
    pane = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Pane0"))
    pane.AddTranslateOp().Set(Gf.Vec3d(0.3, 0.0, 0.0))
    second = bake_of(path, stage)
    versions = [first, second]
    assert first.name == second.name and first.input_hashes != second.input_hashes
    write_bake(first)
    pickled = tmp_path / "versions.pickle"
    pickled.write_bytes(pickle.dumps(versions))
    layer = bake_layer_path(path)

    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(pickled), str(RACE_SECONDS)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    outcomes = {"opened": [0, 0], "stale": 0, "rewritten": 0}
    deadline = time.monotonic() + RACE_SECONDS
    opens = 0
    try:
        while time.monotonic() < deadline:
            which = opens % 2
            opens += 1
            wanted = versions[which]
            bake, status = load_fresh_bake(layer, wanted.name, wanted.input_hashes)
            if bake is None:
                assert not status.fresh and not status.missing, status
                if status.problem:
                    assert "re-written by another process" in status.problem, status.problem
                    outcomes["rewritten"] += 1
                else:
                    assert status.changed, status
                    outcomes["stale"] += 1
                continue
            assert bake.input_hashes == wanted.input_hashes
            for got, want in zip(bake.dfb.blocks, wanted.dfb.blocks, strict=True):
                np.testing.assert_array_equal(got.floats, want.floats)
            np.testing.assert_array_equal(bake.ifb.weight, wanted.ifb.weight)
            outcomes["opened"][which] += 1
    finally:
        out, err = writer.communicate(timeout=120)
    assert writer.returncode == 0, err
    writes = int(out.strip())
    assert writes > 10, f"the writer re-baked only {writes} times: no race"
    # Both versions were opened while the other was being written.
    assert min(outcomes["opened"]) > 0, outcomes
    assert outcomes["stale"] > 0, outcomes
