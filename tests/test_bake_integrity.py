"""A bake is used only when it is the bake asked for, whole and as written
(docs/architecture.md section 3.5; bake/bake_assets.py, bake/input_hashes.py).

* **Identity**: every setting that changes what a bake holds is part of its
  name, so bakes of other settings live side by side instead of replacing
  each other; a layer keeps the `MAX_BAKES` most recently written.
* **The record**: the layer's own values (exposure scale, render origin,
  settings, asset paths...) are covered by a hash like the assets are - a
  hand edit makes the bake stale, never a silently wrong image - and every
  asset the layer names must lie inside the bake's own folder.
* **Verification is freshness**: a truncated or missing asset makes the bake
  stale, so ``bake --if-stale`` re-bakes and ``preview`` re-bakes instead of
  failing.
* **Portable shots**: files are hashed by content and by their path relative
  to the stage, so a shot moved or copied with its bake stays fresh.
* **Only textures are hashed**: a "texture" that is not an image is named,
  never read into a layer others may share; one outside the stage's tree is
  reported.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pxr import Gf, Sdf, UsdShade

from lightspeed.bake import bake_assets
from lightspeed.bake.bake_assets import MAX_BAKES, bake_layer_path, bake_status, list_bakes, \
    load_fresh_bake, read_bake, write_bake
from lightspeed.bake.bake_pipeline import bake_name
from lightspeed.bake.input_hashes import MISSING, NOT_AN_IMAGE, file_hash, scene_input_hashes, \
    texture_hash
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.cli import main
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics, LightspeedError

from test_bake_assets import assert_same_bake, bake_folders, stage_path, synthetic_bake
from test_bake_staleness import LOOK, RES, Shot



def textured_shot(directory: Path) -> Path:
    """The staleness tests' shot: a textured ground (``wood.png`` beside the
    stage) under a sphere light and a rect light with a gobo."""
    return Shot(directory).path


def run_json(capsys, *args) -> tuple[int, dict]:
    code = main([*args, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    return code, json.loads(out[-1])


def bake_cli(capsys, shot: Path, *extra) -> dict:
    code, report = run_json(capsys, "bake", str(shot), "--samples", "1", *extra)
    assert code == 0, report
    return report


# ---------------------------------------------------------------------------
# identity


SETTING_CHANGES = {
    "light samples": lambda s: replace(s, light_samples=s.light_samples + 1),
    "pixel filter": lambda s: replace(s, pixel_filter=PixelFilter("box", s.pixel_filter.width)),
    "filter width": lambda s: replace(s, pixel_filter=PixelFilter(s.pixel_filter.kind, 3.0)),
    "editable set": lambda s: replace(s, editable=("*.inputs:roughness",)),
    "seed": lambda s: replace(s, seed=s.seed + 1),
    "opacity threshold": lambda s: replace(s, opacity_threshold=0.5),
    "depth of field": lambda s: replace(s, depth_of_field=not s.depth_of_field),
}


@pytest.mark.parametrize("change", sorted(SETTING_CHANGES))
def test_every_bake_setting_is_part_of_the_bake_name(tmp_path, change):
    scene = sync_stage(str(textured_shot(tmp_path)))
    settings = BakeSettings(resolution=RES)
    assert bake_name(scene, settings, RES) == bake_name(scene, BakeSettings(resolution=RES),
                                                        RES)
    assert bake_name(scene, SETTING_CHANGES[change](settings), RES) != \
        bake_name(scene, settings, RES)


@pytest.mark.parametrize("option", ["frame", "motion_samples", "material_purpose"])
def test_the_frame_motion_samples_and_material_purpose_are_part_of_the_bake_name(tmp_path,
                                                                                  option):
    shot = textured_shot(tmp_path)
    from pxr import Usd

    stage = Usd.Stage.Open(str(shot))
    stage.SetEndTimeCode(2)
    camera = stage.GetPrimAtPath("/World/Camera")
    camera.GetAttribute("shutter:close").Set(0.5)
    stage.Save()
    base = sync_stage(str(shot))
    other = sync_stage(str(shot), **{"frame": {"frame": 2.0},
                                     "motion_samples": {"motion_samples": 3},
                                     "material_purpose": {"material_purpose": "preview"}}
                       [option])
    settings = BakeSettings(resolution=RES)
    assert bake_name(base, settings, RES) != bake_name(other, settings, RES)


def test_bakes_of_other_light_samples_live_side_by_side(capsys, tmp_path):
    shot = textured_shot(tmp_path)
    first = bake_cli(capsys, shot, "--light-samples", "2")
    second = bake_cli(capsys, shot, "--light-samples", "4")
    assert first["bake"] != second["bake"]
    again = bake_cli(capsys, shot, "--light-samples", "2", "--if-stale")
    assert again["previous"] == "fresh" and again["outputs"] == []
    assert {b.name for b in list_bakes(bake_layer_path(str(shot)))} == \
        {first["bake"], second["bake"]}


def test_a_layer_keeps_the_most_recently_written_bakes_and_their_folders(tmp_path):
    path = stage_path(tmp_path)
    names = [f"bake{i}" for i in range(MAX_BAKES + 2)]
    for i, name in enumerate(names):
        write_bake(synthetic_bake(path, seed=i, name=name))
    kept = {info.name for info in list_bakes(bake_layer_path(path))}
    assert kept == set(names[-MAX_BAKES:])  # the two written first are gone
    folders = bake_folders(tmp_path)
    assert len(folders) == MAX_BAKES and not any(f.startswith(("bake0.", "bake1."))
                                                 for f in folders)
    assert_same_bake(read_bake(bake_layer_path(path), names[-1]),
                     synthetic_bake(path, seed=len(names) - 1, name=names[-1]))


# ---------------------------------------------------------------------------
# the layer's record


def edit_layer(layer_path: str, bake: str, edit) -> None:
    """Edit the bake's prim in the layer file by hand, as a user would."""
    layer = Sdf.Layer.OpenAsAnonymous(layer_path)
    spec = bake_assets._bake_specs(layer)[bake]
    edit(spec)
    Path(layer_path).write_text(layer.ExportToString())


def set_attribute(name, value):
    def edit(spec):
        spec.attributes[f"lightspeed:{name}"].default = value
    return edit


HAND_EDITS = {
    "exposureScale": set_attribute("exposureScale", 4.0),
    "renderOrigin": set_attribute("renderOrigin", Gf.Vec3d(0.0, 0.0, 0.0)),
    "settings:samples": set_attribute("settings:samples", 5),
    "frame": set_attribute("frame", 2.0),
    "stagePath": set_attribute("stagePath", "../other.usda"),
    "lightVariants": set_attribute("lightVariants", "{}"),
    "inputHashes": lambda spec: spec.SetInfo("customData", {"lightspeed": {
        **dict(spec.customData)["lightspeed"],
        "inputHashes": {"format": "x"}}}),
}


@pytest.mark.parametrize("edit", sorted(HAND_EDITS))
def test_a_hand_edited_layer_value_makes_the_bake_stale(tmp_path, edit):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    layer = bake_layer_path(bake.stage_path)
    edit_layer(layer, bake.name, HAND_EDITS[edit])
    status = bake_status(layer, bake.name, bake.input_hashes)
    assert not status.fresh and "record" in status.problem
    assert load_fresh_bake(layer, bake.name, bake.input_hashes)[0] is None
    with pytest.raises(LightspeedError, match="record"):
        read_bake(layer, bake.name)


def resign(spec) -> None:
    """What a forger would do: recompute the record hash after the edit."""
    data = dict(dict(spec.customData)["lightspeed"])
    data["recordHash"] = bake_assets._record_hash(spec)
    spec.customData = {"lightspeed": data}


def shaders_pointing_at(target: str):
    def edit(spec):
        shaders = json.loads(spec.attributes["lightspeed:shaders"].default)
        for entry in shaders.values():
            for variant in entry["glsl"]:
                entry["glsl"][variant] = target
        spec.attributes["lightspeed:shaders"].default = json.dumps(shaders)
        resign(spec)
    return edit


def dfb_at(target: str):
    def edit(spec):
        spec.attributes["lightspeed:assets:dfb"].default = Sdf.AssetPath(target)
        resign(spec)
    return edit


def folder_at(target: str):
    def edit(spec):
        spec.attributes["lightspeed:folder"].default = target
        resign(spec)
    return edit


@pytest.mark.parametrize("escape", ["glsl ../", "glsl absolute", "dfb ../", "folder ..",
                                    "glsl symlink"])
def test_an_asset_outside_the_bake_folder_is_refused_even_with_a_forged_hash(tmp_path, escape):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    layer = bake_layer_path(bake.stage_path)
    outside = tmp_path / "x.frag"
    outside.write_text("void main() {}\n")
    [folder] = bake_folders(tmp_path)
    link = tmp_path / "shot.lightspeed" / folder / "glsl" / "link.frag"
    link.symlink_to(outside)
    edit = {"glsl ../": shaders_pointing_at("../../x.frag"),
            "glsl absolute": shaders_pointing_at(str(outside)),
            "dfb ../": dfb_at("./x.frag"),
            "folder ..": folder_at(".."),
            "glsl symlink": shaders_pointing_at("glsl/link.frag")}[escape]
    edit_layer(layer, bake.name, edit)
    with pytest.raises(LightspeedError, match="outside its bake folder|not a folder"):
        read_bake(layer, bake.name)
    bake_found, status = load_fresh_bake(layer, bake.name, bake.input_hashes)
    assert bake_found is None and status.problem


# ---------------------------------------------------------------------------
# verification failure is staleness


def truncate_an_asset(tmp_path: Path, name: str = "dfb.exr") -> Path:
    [asset] = [p for p in (tmp_path / "shot.lightspeed").rglob(name)]
    asset.write_bytes(asset.read_bytes()[:100])
    return asset


def test_a_truncated_asset_makes_bake_if_stale_bake_again(capsys, tmp_path):
    shot = textured_shot(tmp_path)
    first = bake_cli(capsys, shot)
    asset = truncate_an_asset(tmp_path)
    again = bake_cli(capsys, shot, "--if-stale")
    assert again["previous"] == "stale" and str(asset) in again["problem"]
    assert again["outputs"]  # baked again
    assert bake_cli(capsys, shot, "--if-stale")["previous"] == "fresh"
    assert again["bake"] == first["bake"]


def test_a_truncated_asset_makes_preview_bake_again_instead_of_failing(capsys, tmp_path):
    shot = textured_shot(tmp_path)
    bake_cli(capsys, shot)
    truncate_an_asset(tmp_path, "ifb.exr")
    code, report = run_json(capsys, "preview", str(shot), "--samples", "1",
                            "--out", str(tmp_path / "preview.exr"))
    assert code == 0, report
    assert report["previous"] == "stale"
    assert any("corrupt" in w for w in report["warnings"])


def test_a_deleted_asset_is_stale_not_an_error(tmp_path):
    shot = textured_shot(tmp_path)
    scene = sync_stage(str(shot))
    settings = BakeSettings(resolution=RES, samples=1)
    from lightspeed.bake.bake_pipeline import bake_shot

    bake, _ = bake_shot(scene, settings)
    bake.input_hashes = scene_input_hashes(scene, settings)
    write_bake(bake)
    [asset] = (tmp_path / "shot.lightspeed").rglob("shadow.exr")
    asset.unlink()
    status = bake_status(bake_layer_path(str(shot)), bake.name, bake.input_hashes)
    assert not status.fresh and "missing" in status.problem
    assert load_fresh_bake(bake_layer_path(str(shot)), bake.name, bake.input_hashes)[0] is None


# ---------------------------------------------------------------------------
# portable shots


@pytest.mark.parametrize("how", ["moved", "copied"])
def test_a_moved_or_copied_shot_keeps_its_bake_fresh(capsys, tmp_path, how):
    original = tmp_path / "a" / "deep"
    original.mkdir(parents=True)
    shot = textured_shot(original)
    first = bake_cli(capsys, shot)
    elsewhere = tmp_path / "b"
    (shutil.move if how == "moved" else shutil.copytree)(str(original), str(elsewhere))
    moved_shot = elsewhere / shot.name
    again = bake_cli(capsys, moved_shot, "--if-stale")
    assert (again["previous"], again["bake"], again["outputs"]) == ("fresh", first["bake"], [])
    code, report = run_json(capsys, "preview", str(moved_shot), "--samples", "1", "--no-bake",
                            "--out", str(tmp_path / "preview.exr"))
    assert code == 0, report
    assert report["previous"] == "fresh"
    # Its bake knows where its stage is now.
    [info] = list_bakes(bake_layer_path(str(moved_shot)))
    assert info.stage_path == str(moved_shot)


def test_a_texture_is_named_relative_to_the_stage(tmp_path):
    shot = textured_shot(tmp_path)
    hashes = scene_input_hashes(sync_stage(str(shot)), BakeSettings(resolution=RES))
    assert "texture:wood.png" in hashes
    assert not any(str(tmp_path) in key or str(tmp_path) in value
                   for key, value in hashes.items())


# ---------------------------------------------------------------------------
# what may be hashed


def test_a_texture_that_is_not_an_image_is_not_hashed_and_is_named(tmp_path):
    shot = textured_shot(tmp_path)
    secret = tmp_path / "secret.txt"
    secret.write_text("root:$6$notahash:19000:0:99999:7:::\n")
    from pxr import Usd

    stage = Usd.Stage.Open(str(shot))
    UsdShade.Shader(stage.GetPrimAtPath(f"{LOOK}/Image")).GetInput("file").Set(
        "./secret.txt")
    stage.Save()
    diagnostics = Diagnostics()
    hashes = scene_input_hashes(sync_stage(str(shot), diagnostics=diagnostics),
                                BakeSettings(resolution=RES), diagnostics=diagnostics)
    # Nothing derived from the file's bytes reaches the hashes a layer records.
    assert file_hash(str(secret)) not in hashes.values()
    assert hashes.get("texture:secret.txt", NOT_AN_IMAGE) == NOT_AN_IMAGE
    assert any("secret.txt" in f"{w.where} {w.message}" for w in diagnostics.warnings)
    secret.write_text("something else entirely\n")
    assert scene_input_hashes(sync_stage(str(shot)), BakeSettings(resolution=RES)) == hashes


def test_only_a_file_that_opens_as_an_image_is_hashed(tmp_path):
    """The hash itself refuses non-images, whoever filled the scene (a
    host that is not USD hands in resolved paths as they are)."""
    secret = tmp_path / "shadow"
    secret.write_text("root:x:0:0\n")
    image = tmp_path / "wood.png"
    Image.fromarray(np.zeros((2, 2, 3), np.uint8), "RGB").save(image)
    diagnostics = Diagnostics()
    assert texture_hash(str(secret), diagnostics) == NOT_AN_IMAGE
    assert [w.where for w in diagnostics.by_category("not-an-image")] == [str(secret)]
    assert texture_hash(str(image)) == file_hash(str(image))
    assert texture_hash(str(tmp_path / "gone.png")) == MISSING


def test_a_texture_outside_the_stage_folder_is_reported_and_kept_absolute(tmp_path):
    library = tmp_path / "library"
    library.mkdir()
    shots = tmp_path / "shots"
    shots.mkdir()
    shot = textured_shot(shots)
    shutil.move(str(shots / "wood.png"), str(library / "wood.png"))
    from pxr import Usd

    stage = Usd.Stage.Open(str(shot))
    UsdShade.Shader(stage.GetPrimAtPath(f"{LOOK}/Image")).GetInput("file").Set(
        "../library/wood.png")
    stage.Save()
    diagnostics = Diagnostics()
    hashes = scene_input_hashes(sync_stage(str(shot)), BakeSettings(resolution=RES),
                                diagnostics=diagnostics)
    texture = str(library / "wood.png")
    assert f"texture:{texture}" in hashes
    assert [w.where for w in diagnostics.by_category("asset-outside-stage")] == [texture]
