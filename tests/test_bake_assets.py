"""The bake on disk (bake/bake_assets.py, docs/architecture.md section 3.5).

Synthetic bakes built from random arrays go through the writer and the reader:
every array must come back bit for bit, several bakes must live side by side,
a crash at any step of a write must leave the previous bake readable, the
layer must sublayer into the shot, and bad folders or files must be reported
by name.
"""
from __future__ import annotations

import dataclasses
import math
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from pxr import Sdf, Usd

from lightspeed.bake import bake_assets
from lightspeed.bake.bake_assets import (
    DFB_FILE,
    GRAPH_FILE,
    IFB_FILE,
    IMAGE_WIDTH,
    SHADOW_FILE,
    TEMP_PREFIX,
    WRITE_STEPS,
    SimulatedCrash,
    bake_folder_path,
    bake_layer_path,
    list_bakes,
    read_bake,
    write_bake,
)
from lightspeed.bake.deep_framebuffer import BACKGROUND, DeepFramebuffer, DeepFramebufferBlock
from lightspeed.bake.indirect_framebuffer import IndirectFramebuffer
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.shadow_geometry import ShadowGeometry
from lightspeed.bake.shot_bake import BakeSettings, MaterialShaders, ShotBake
from lightspeed.specialize import ir
from lightspeed.specialize.channel_layout import ChannelLayout
from lightspeed.specialize.diagnostics import LightspeedError

sys.path.insert(0, str(Path(__file__).parent))
from stage_factory import add_quad, add_top_camera, lambert_material, new_stage  # noqa: E402

LITERALS = {"ks": (0.25, 0.5, 1.0), "on": True, "count": 7, "ior": 1.5}
ALIASES = {"uv2": "uv"}


# ---------------------------------------------------------------------------
# synthetic bakes


def random_bits(rng, shape) -> np.ndarray:
    """float32 values from random bit patterns: NaNs with payloads, infs,
    denormals and -0 included, so only a bit-exact store round-trips."""
    return rng.integers(0, 2**32, size=shape, dtype=np.uint32).view(np.float32)


def material_layout() -> ChannelLayout:
    layout = ChannelLayout.build([
        ("P", ir.POINT), ("seed", ir.INT), ("uv", ir.FLOAT2), ("uv2", ir.FLOAT2),
        ("kd", ir.COLOR), ("ks", ir.COLOR), ("on", ir.BOOL), ("count", ir.INT),
        ("ior", ir.FLOAT), ("xf", ir.MATRIX)])
    return layout.with_compression(LITERALS, ALIASES)


def synthetic_bake(stage_path: str, *, seed: int = 0, name: str = "cam",
                   width: int = 9, height: int = 5, camera: str = "/World/Camera") -> ShotBake:
    rng = np.random.default_rng(seed)
    layouts = [material_layout(), ChannelLayout.build([("emission", ir.COLOR)]),
               ChannelLayout.build([("id", ir.INT)])]
    materials = ["/World/Looks/Red", BACKGROUND, "/World/Looks/Blue"]
    rows = [int(rng.integers(3, 40)), int(rng.integers(1, 9)), 0]  # the last block is empty
    sample_count = sum(rows)
    ids = rng.permutation(sample_count).astype(np.int32)
    blocks, start = [], 0
    for material, layout, n in zip(materials, layouts, rows):
        samples = np.sort(ids[start:start + n])
        start += n
        blocks.append(DeepFramebufferBlock(
            material, samples, rng.integers(0, 50, n).astype(np.int32), layout,
            random_bits(rng, (n, layout.float_slots)),
            rng.integers(0, 2**32, (n, layout.int_slots), dtype=np.uint32),
            {"dynamic_scalars": 31, "literal_channels": sorted(LITERALS), "seed": seed,
             "aliased_channels": dict(ALIASES), "shape": (n, layout.float_slots)}))
    pixels = width * height
    counts = rng.integers(0, 5, pixels)
    counts[0] = 0  # a pixel without entries
    counts[-1] = 11  # and one with many
    offsets = np.zeros(pixels + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    entries = int(offsets[-1])
    depth = rng.random((height, width)).astype(np.float32)
    depth[0, 0] = np.inf
    front = rng.integers(-1, sample_count, (height, width)).astype(np.int32)
    front[0, 0] = -1
    ifb = IndirectFramebuffer(width, height, offsets,
                              rng.integers(0, sample_count, entries).astype(np.int32),
                              rng.random(entries).astype(np.float32),
                              rng.random((height, width)).astype(np.float32), depth,
                              rng.integers(0, 2**32, (height, width), dtype=np.uint32), front,
                              {"coalesced": int(rng.integers(100)), "culled": 2})
    vertices, triangles = int(rng.integers(3, 30)), int(rng.integers(1, 20))
    shadow = ShadowGeometry(random_bits(rng, (vertices, 3)),
                            rng.integers(0, vertices, (triangles, 3)).astype(np.int32),
                            rng.integers(1, 50, triangles).astype(np.int32),
                            rng.random(triangles) < 0.5, rng.random(triangles) < 0.5,
                            rng.random(triangles).astype(np.float32))
    shaders = {
        "/World/Looks/Red": MaterialShaders(
            "/World/Looks/Red",
            {"ambient": "#version 330\n// ambient\r\nvoid main() {}\n",
             "sphere_k4": f"#version 330\n// seed {seed} \u00e9\nvoid main() {{}}\n",
             "rect/textured": "// a variant key that is not a file name\n"},
            {"/World/Looks/Red/Surface.inputs:roughness": ("u_roughness", "float"),
             "/World/Looks/Red.inputs:tint": ("u_tint", "color")}),
        BACKGROUND: MaterialShaders(BACKGROUND, {"dome_k4": "void main() {}\n"}, {}),
    }
    settings = BakeSettings(resolution=(width, height), samples=3, seed=12345 + seed,
                            light_samples=2, pixel_filter=PixelFilter("triangle", 1.5),
                            opacity_threshold=0.97, depth_of_field=False,
                            shading_rate=1.0 / 3.0, editable=("*.inputs:roughness", "/A/*"))
    return ShotBake(
        name=name, stage_path=stage_path, camera_path=camera, frame=1001.0 + seed / 7.0,
        width=width, height=height, settings=settings,
        render_origin=rng.normal(size=3) * 1e3, exposure_scale=2.0 ** rng.normal(),
        dfb=DeepFramebuffer(blocks, sample_count), ifb=ifb, shadow_geometry=shadow,
        shaders=shaders, light_variants={"sphere_k4": ["/World/Key", "/World/Fill"],
                                         "dome_k4": ["/World/Sky"]},
        graph={"nodes": [{"id": "shade", "kind": "shading", "ports": ("in", "out")}],
               "edges": [["shade", "resolve"]], "sizes": {1: (width, height)}},
        input_hashes={"mesh:/World/Ground": f"{seed:020x}", "camera:/World/Camera": "ab" * 10,
                      "texture:/tmp/a b/wood.png": "missing", "format": "lightspeed-bake/1"},
        stats={"entries": entries, "seconds": 0.25 + seed, "per_block": [1, 2, 3]})


def assert_identical_arrays(a, b, what: str) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert (a.dtype, a.shape) == (b.dtype, b.shape), what
    assert a.tobytes() == b.tobytes(), what


def assert_same_bake(got: ShotBake, want: ShotBake) -> None:
    """Every field equal; every array of the same dtype, shape and bits."""
    for f in dataclasses.fields(ShotBake):
        if f.name in ("dfb", "ifb", "shadow_geometry", "render_origin"):
            continue
        assert getattr(got, f.name) == getattr(want, f.name), f.name
    assert_identical_arrays(got.render_origin, want.render_origin.astype(np.float64),
                            "render_origin")
    assert got.dfb.sample_count == want.dfb.sample_count
    assert len(got.dfb.blocks) == len(want.dfb.blocks)
    for g, w in zip(got.dfb.blocks, want.dfb.blocks):
        assert (g.material, g.layout, g.compression) == (w.material, w.layout, w.compression)
        for name in ("samples", "prim_id", "floats", "ints"):
            assert_identical_arrays(getattr(g, name), getattr(w, name), f"{w.material} {name}")
    for f in dataclasses.fields(IndirectFramebuffer):
        g, w = getattr(got.ifb, f.name), getattr(want.ifb, f.name)
        if isinstance(w, np.ndarray):
            assert_identical_arrays(g, w, f"ifb {f.name}")
        else:
            assert g == w, f"ifb {f.name}"
    for f in dataclasses.fields(ShadowGeometry):
        assert_identical_arrays(getattr(got.shadow_geometry, f.name),
                                getattr(want.shadow_geometry, f.name), f"shadow {f.name}")


def stage_path(tmp_path: Path) -> str:
    return str(tmp_path / "shot.usda")


def bake_folders(tmp_path: Path) -> list[str]:
    return sorted(e for e in os.listdir(tmp_path / "shot.lightspeed") if not e.startswith(".lock"))


# ---------------------------------------------------------------------------
# round trip and file layout


def test_every_field_and_array_round_trips_bit_exact(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    assert_same_bake(read_bake(bake_layer_path(bake.stage_path)), bake)


def test_channel_literals_keep_their_python_types(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    layout = read_bake(bake_layer_path(bake.stage_path)).dfb.blocks[0].layout
    for name, value in LITERALS.items():
        assert type(layout.channels[name].literal) is type(value)
        assert layout.channels[name].literal == value
    assert {n: c.alias_of for n, c in layout.channels.items() if c.alias_of} == ALIASES


def test_layer_and_asset_folder_sit_beside_the_stage(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    written = write_bake(bake)
    layer = bake_layer_path(bake.stage_path)
    assert layer == str(tmp_path / "shot.lightspeed.usda")
    assert bake_folder_path(layer) == str(tmp_path / "shot.lightspeed")
    [folder] = bake_folders(tmp_path)
    assert folder.startswith(f"{bake.name}.")
    root = tmp_path / "shot.lightspeed" / folder
    glsl = sorted(str(p.relative_to(root)) for p in (root / "glsl").rglob("*.frag"))
    assert len(glsl) == sum(len(s.glsl) for s in bake.shaders.values())
    assert sorted(os.listdir(root)) == sorted([DFB_FILE, IFB_FILE, SHADOW_FILE, GRAPH_FILE, "glsl"])
    assert written[0] == layer
    assert sorted(written[1:]) == sorted(str(root / f) for f in
                                         [DFB_FILE, IFB_FILE, SHADOW_FILE, GRAPH_FILE] + glsl)


def open_exr(tmp_path: Path, file: str):
    [folder] = bake_folders(tmp_path)
    return OpenEXR.File(str(tmp_path / "shot.lightspeed" / folder / file), separate_channels=True)


def test_dfb_has_one_zip_part_per_block_with_rows_in_fixed_width_images(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    parts = open_exr(tmp_path, DFB_FILE).parts
    assert len(parts) == len(bake.dfb.blocks)
    for part, block in zip(parts, bake.dfb.blocks):
        header = part.header
        assert header["compression"] == OpenEXR.ZIP_COMPRESSION
        assert header["lightspeed:material"] == block.material
        assert header["lightspeed:rows"] == block.rows
        expected = {"sample", "primId"} | {f"f{s:03d}" for s in range(block.layout.float_slots)} \
            | {f"i{s:03d}" for s in range(block.layout.int_slots)}
        assert set(part.channels) == expected
        height = max(1, math.ceil(block.rows / IMAGE_WIDTH))
        assert part.channels["sample"].pixels.shape == (height, IMAGE_WIDTH)
        assert_identical_arrays(part.channels["sample"].pixels.ravel()[:block.rows],
                                block.samples.view(np.uint32), "sample channel")


def test_ifb_entries_are_a_deep_part_holding_each_pixels_csr_entries(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    parts = {p.name(): p for p in open_exr(tmp_path, IFB_FILE).parts}
    deep = parts["entries"]
    assert deep.header["type"] == OpenEXR.deepscanline
    assert deep.header["compression"] == OpenEXR.ZIPS_COMPRESSION
    counts = [0 if p is None else len(p) for p in deep.channels["weight"].pixels.ravel()]
    assert counts == np.diff(bake.ifb.offsets).tolist()
    pixels = parts["pixels"]
    assert set(pixels.channels) == {"alpha", "depth", "primId", "frontSample"}
    # -1 ("no front sample") is stored distinctly from every id.
    stored = pixels.channels["frontSample"].pixels
    assert set(stored[bake.ifb.front_sample == -1].tolist()) == {0}
    assert (stored[bake.ifb.front_sample >= 0] > 0).all()


def test_ifb_with_no_entries_at_all_round_trips(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    ifb = bake.ifb
    bake.ifb = dataclasses.replace(ifb, offsets=np.zeros(ifb.pixels + 1, np.int64),
                                   sample=np.zeros(0, np.int32), weight=np.zeros(0, np.float32))
    write_bake(bake)
    assert_same_bake(read_bake(bake_layer_path(bake.stage_path)), bake)


def test_shadow_geometry_flags_pack_opaque_and_double_sided(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    parts = {p.name(): p for p in open_exr(tmp_path, SHADOW_FILE).parts}
    shadow = bake.shadow_geometry
    flags = parts["triangles"].channels["flags"].pixels.ravel()[:shadow.triangle_count]
    assert ((flags & 1) != 0).tolist() == shadow.opaque.tolist()
    assert ((flags & 2) != 0).tolist() == shadow.double_sided.tolist()


def test_every_bake_setting_is_an_attribute_of_the_bake_prim(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    stage = Usd.Stage.Open(bake_layer_path(bake.stage_path))
    prim = stage.GetPrimAtPath(f"/Lightspeed/Bakes/{bake.name}")
    assert prim.GetTypeName() == "Scope"

    def camel(name):
        head, *rest = name.split("_")
        return head + "".join(w.title() for w in rest)

    for f in dataclasses.fields(BakeSettings):
        assert prim.GetAttribute(f"lightspeed:settings:{camel(f.name)}").HasAuthoredValue(), f.name
    assert prim.GetAttribute("lightspeed:settings:pixelFilterWidth").Get() == 1.5
    assert prim.GetRelationship("lightspeed:camera").GetTargets() == [Sdf.Path(bake.camera_path)]
    assert tuple(prim.GetAttribute("lightspeed:renderOrigin").Get()) == \
        tuple(bake.render_origin.tolist())


# ---------------------------------------------------------------------------
# several bakes in one layer


def test_bakes_live_side_by_side_and_rewriting_one_leaves_the_others(tmp_path):
    path = stage_path(tmp_path)
    a = synthetic_bake(path, seed=1, name="cam")
    b = synthetic_bake(path, seed=2, name="cam:/World/Side@spp9", camera="/World/Side")
    write_bake(a)
    write_bake(b)
    layer = bake_layer_path(path)
    assert [(i.name, i.camera_path) for i in list_bakes(layer)] == \
        sorted([(a.name, a.camera_path), (b.name, b.camera_path)])
    b_folder = next(i.folder for i in list_bakes(layer) if i.name == b.name)
    b_files = {p: p.read_bytes() for p in Path(b_folder).rglob("*") if p.is_file()}
    old_a_folder = next(i.folder for i in list_bakes(layer) if i.name == a.name)

    a2 = synthetic_bake(path, seed=3, name="cam")
    write_bake(a2)
    assert_same_bake(read_bake(layer, a.name), a2)
    assert_same_bake(read_bake(layer, b.name), b)
    assert {p: p.read_bytes() for p in Path(b_folder).rglob("*") if p.is_file()} == b_files
    assert not os.path.exists(old_a_folder)  # superseded, swept
    assert len(bake_folders(tmp_path)) == 2


def test_reading_without_a_name_needs_exactly_one_bake(tmp_path):
    path = stage_path(tmp_path)
    write_bake(synthetic_bake(path, name="left"))
    write_bake(synthetic_bake(path, name="right"))
    with pytest.raises(LightspeedError, match="left, right"):
        read_bake(bake_layer_path(path))
    with pytest.raises(LightspeedError, match="no bake named 'top'.*left, right"):
        read_bake(bake_layer_path(path), "top")


def test_an_identical_rewrite_keeps_the_same_folder(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    before = bake_folders(tmp_path)
    write_bake(bake)
    assert bake_folders(tmp_path) == before
    assert_same_bake(read_bake(bake_layer_path(bake.stage_path)), bake)


# ---------------------------------------------------------------------------
# atomicity


@pytest.mark.parametrize("step", WRITE_STEPS)
def test_a_crash_after_any_step_leaves_a_complete_readable_bake(tmp_path, step):
    path = stage_path(tmp_path)
    layer = bake_layer_path(path)
    old, new = synthetic_bake(path, seed=1), synthetic_bake(path, seed=2)
    write_bake(old)
    old_folders = bake_folders(tmp_path)
    with pytest.raises(SimulatedCrash):
        write_bake(new, _fail_after=step)
    committed = WRITE_STEPS.index(step) >= WRITE_STEPS.index("layer")
    assert_same_bake(read_bake(layer), new if committed else old)
    leftovers = bake_folders(tmp_path)
    assert not [f for f in leftovers if f.startswith(TEMP_PREFIX)]
    if not committed:
        assert leftovers == old_folders
    # The next write finishes whatever the crash left undone.
    write_bake(new)
    assert_same_bake(read_bake(layer), new)
    [folder] = bake_folders(tmp_path)
    assert folder not in old_folders


def test_a_crash_before_the_first_bake_leaves_no_layer(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    with pytest.raises(SimulatedCrash):
        write_bake(bake, _fail_after="folder")
    assert not os.path.exists(bake_layer_path(bake.stage_path))
    assert bake_folders(tmp_path) == []
    assert list_bakes(bake_layer_path(bake.stage_path)) == []


KILL_SCRIPT = """
import os, pickle, sys
from lightspeed.bake import bake_assets

def die(step, fail_after):
    if step == "ifb":
        os._exit(17)  # no cleanup, as when the process is killed

bake_assets._checkpoint = die
with open(sys.argv[1], "rb") as f:
    bake_assets.write_bake(pickle.load(f))
"""


def write_in_its_own_process(tmp_path: Path, script: str, bake: ShotBake):
    """Run ``script`` - which writes the bake pickled at ``sys.argv[1]`` -
    in a process of its own (to be killed mid-write)."""
    pickled = tmp_path / "bake.pickle"
    pickled.write_bytes(pickle.dumps(bake))
    return subprocess.run([sys.executable, "-c", script, str(pickled)], capture_output=True)


def test_a_killed_writer_leaves_a_temp_folder_readers_ignore_and_the_next_write_sweeps(tmp_path):
    path = stage_path(tmp_path)
    old, new = synthetic_bake(path, seed=1), synthetic_bake(path, seed=2)
    write_bake(old)
    run = write_in_its_own_process(tmp_path, KILL_SCRIPT, new)
    assert run.returncode == 17, run.stderr.decode()
    assert [f for f in bake_folders(tmp_path) if f.startswith(TEMP_PREFIX)]
    assert_same_bake(read_bake(bake_layer_path(path)), old)
    write_bake(new)
    assert not [f for f in bake_folders(tmp_path) if f.startswith(TEMP_PREFIX)]
    assert_same_bake(read_bake(bake_layer_path(path)), new)


# ---------------------------------------------------------------------------
# the layer in a pipeline


def test_the_layer_sublayers_into_the_shot_without_clashing(tmp_path):
    path = stage_path(tmp_path)
    shot = new_stage(Path(path))
    add_top_camera(shot, 4.0, (9, 5))
    add_quad(shot, "/World/Ground", 1.0, material=lambert_material(shot, "/World/Looks/Red"))
    shot.Save()
    shot_roots = {str(p.GetPath()) for p in shot.GetPseudoRoot().GetChildren()}
    bake = synthetic_bake(path)
    write_bake(bake)
    layer_path = bake_layer_path(path)
    layer = Sdf.Layer.OpenAsAnonymous(layer_path)
    assert [p.name for p in layer.rootPrims] == ["Lightspeed"]

    shot.GetRootLayer().subLayerPaths.append(os.path.basename(layer_path))
    shot.Save()
    composed = Usd.Stage.Open(path)
    prim = composed.GetPrimAtPath(f"/Lightspeed/Bakes/{bake.name}")
    assert prim.IsValid() and prim.GetTypeName() == "Scope"
    [target] = prim.GetRelationship("lightspeed:camera").GetTargets()
    assert composed.GetPrimAtPath(target).GetTypeName() == "Camera"
    info = list_bakes(layer_path)[0]
    dfb = prim.GetAttribute("lightspeed:assets:dfb").Get()
    assert os.path.samefile(dfb.resolvedPath, os.path.join(info.folder, DFB_FILE))
    glsl = prim.GetAttribute("lightspeed:assets:glsl").Get()
    assert len(glsl) == sum(len(s.glsl) for s in bake.shaders.values())
    assert all(os.path.isfile(a.resolvedPath) for a in glsl)
    # The shot's own prims are untouched by the sublayer.
    assert composed.GetPrimAtPath("/World/Ground").GetTypeName() == "Mesh"
    assert {str(p.GetPath()) for p in composed.GetPseudoRoot().GetChildren()} == \
        shot_roots | {"/Lightspeed"}


# ---------------------------------------------------------------------------
# errors name what is at fault


def test_an_unusable_output_folder_is_named(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    blocker = tmp_path / "shot.lightspeed"
    blocker.write_text("a file where the bake folder should be")
    with pytest.raises(LightspeedError) as error:
        write_bake(bake)
    assert error.value.where == str(blocker)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="permissions do not bind root")
def test_a_read_only_output_folder_is_named(tmp_path):
    folder = tmp_path / "shot.lightspeed"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(LightspeedError) as error:
            write_bake(synthetic_bake(stage_path(tmp_path)))
        assert str(folder) in str(error.value)
    finally:
        folder.chmod(0o700)


def test_a_failing_disk_mid_write_is_reported_and_keeps_the_previous_bake(tmp_path, monkeypatch):
    path = stage_path(tmp_path)
    old = synthetic_bake(path, seed=1)
    write_bake(old)
    folders = bake_folders(tmp_path)

    def rename(source, target):
        raise OSError(28, "No space left on device", source)

    monkeypatch.setattr(bake_assets.os, "rename", rename)
    with pytest.raises(LightspeedError, match="no space left on device") as error:
        write_bake(synthetic_bake(path, seed=2))
    assert error.value.where == bake_folder_path(bake_layer_path(path))
    monkeypatch.undo()
    assert bake_folders(tmp_path) == folders
    assert_same_bake(read_bake(bake_layer_path(path)), old)


@pytest.mark.parametrize("file", [DFB_FILE, IFB_FILE, SHADOW_FILE, GRAPH_FILE])
def test_a_corrupt_asset_is_reported_by_file(tmp_path, file):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    [folder] = bake_folders(tmp_path)
    target = tmp_path / "shot.lightspeed" / folder / file
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    with pytest.raises(LightspeedError) as error:
        read_bake(bake_layer_path(bake.stage_path))
    assert error.value.where == str(target)


def test_a_missing_asset_is_reported_by_file(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    [folder] = bake_folders(tmp_path)
    target = tmp_path / "shot.lightspeed" / folder / IFB_FILE
    target.unlink()
    with pytest.raises(LightspeedError, match="missing") as error:
        read_bake(bake_layer_path(bake.stage_path))
    assert error.value.where == str(target)


def test_an_undecodable_exr_is_reported_by_file(tmp_path):
    # Even without the hash check (the decoder is called directly) the
    # decoder's failure names the file.
    bake = synthetic_bake(stage_path(tmp_path))
    write_bake(bake)
    [folder] = bake_folders(tmp_path)
    target = tmp_path / "shot.lightspeed" / folder / DFB_FILE
    target.write_bytes(target.read_bytes()[:200])
    with pytest.raises(LightspeedError) as error:
        bake_assets._read_dfb(str(target))
    assert error.value.where == str(target)


def test_a_corrupt_layer_is_reported_and_not_overwritten(tmp_path):
    bake = synthetic_bake(stage_path(tmp_path))
    layer = Path(bake_layer_path(bake.stage_path))
    layer.write_text("#usda 1.0\nthis is not usda\n")
    with pytest.raises(LightspeedError) as error:
        read_bake(str(layer))
    assert error.value.where == str(layer)
    with pytest.raises(LightspeedError):
        write_bake(bake)
    assert layer.read_text() == "#usda 1.0\nthis is not usda\n"
