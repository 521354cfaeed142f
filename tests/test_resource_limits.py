"""Requests too big for the machine are refused before they allocate.

A bake or reference render estimates its peak memory from its settings and
the scene (`lightspeed.bake.memory_estimate`) and, when that exceeds what
the process may still allocate, fails with one line naming the setting that
drives the estimate, the estimate and the machine's memory - from the
command line and through the render delegate alike.  The estimate itself is
held to the peak RSS (``VmHWM``) of real bakes and renders in
subprocesses, within a factor of two.

Every command run here runs in a subprocess under ``ulimit -v`` of
`LIMIT`: the refusals then do not depend on this machine's size, and a
regression that allocated after all would hit MemoryError there instead of
taking a machine shared with others."""
from __future__ import annotations

import math
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest
from pxr import Gf, UsdGeom, Vt

from lightspeed.bake.memory_estimate import (GIB, MIB, MachineMemory, MemoryLimitError,
                                             check_memory, estimate_bake_memory,
                                             estimate_render_memory, format_bytes,
                                             machine_memory)
from lightspeed.bake.pixel_filter import PixelFilter
from lightspeed.bake.reference_render import ReferenceSettings
from lightspeed.bake.shot_bake import BakeSettings
from lightspeed.cli import sync_shot, bake_settings, build_parser, reference_settings
from lightspeed.delegate.scene_sync import sync_stage
from lightspeed.specialize.diagnostics import Diagnostics

from bake_scenes import oracle_shot
from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage

LIMIT = 4 * GIB  # address space of every command run here
# The child runs the CLI and reports its own peak RSS: VmHWM, the high-water
# mark of its own address space.  Not ru_maxrss: Linux carries that across
# fork and exec, so a child of a large process (pytest late in the suite)
# reports its parent's peak instead of its own.
CHILD = ("import sys\n"
         "from lightspeed.cli import main\n"
         "code = main(sys.argv[2:])\n"
         "peak = next(int(line.split()[1]) * 1024 for line in open('/proc/self/status')\n"
         "            if line.startswith('VmHWM:'))\n"
         "with open(sys.argv[1], 'w') as f:\n"
         "    f.write(str(peak))\n"
         "sys.exit(code)\n")


def run_limited(tmp_path: Path, *args: str, limit: int = LIMIT):
    """(exit status, stderr lines, peak RSS in bytes) of ``lightspeed ARGS``
    in a subprocess whose address space is ``limit``."""
    rss_file = tmp_path / f"rss-{len(list(tmp_path.glob('rss-*')))}.txt"

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    proc = subprocess.run([sys.executable, "-c", CHILD, str(rss_file), *args],
                          capture_output=True, text=True, timeout=600, preexec_fn=cap,
                          cwd=tmp_path)
    rss = int(rss_file.read_text()) if rss_file.exists() else None
    return proc.returncode, proc.stderr.splitlines(), rss


def quad_stage(directory: Path, resolution=(8, 8)) -> Path:
    """An opaque ground under a sun and a sampled sphere light."""
    path = directory / "quad.usda"
    stage = new_stage(path)
    add_top_camera(stage, 2.0, resolution)
    add_quad(stage, "/World/Ground", 5.0, material=lambert_material(stage, "/World/Looks/G"))
    add_light(stage, "distant", "/World/Sun", (0, 0, 5), angle=0.0, intensity=math.pi)
    add_light(stage, "sphere", "/World/Bulb", (0.3, 0.2, 0.7), radius=0.2, intensity=3.0)
    stage.Save()
    return path


@pytest.fixture(scope="module")
def quad(tmp_path_factory) -> Path:
    return quad_stage(tmp_path_factory.mktemp("limits"))


def cli_estimate(command: str, stage: Path, *options: str):
    """The estimate for the settings ``lightspeed COMMAND STAGE OPTIONS``
    parses to, of the scene it syncs."""
    args = build_parser().parse_args([command, str(stage), *options])
    scene = sync_shot(str(stage), args, Diagnostics(), lambda *_: None)
    if command == "render":
        return estimate_render_memory(scene, reference_settings(args, shadows=True))
    if command == "preview":
        return estimate_bake_memory(scene, bake_settings(args, ()))
    return estimate_bake_memory(scene, bake_settings(args))


# ------------------------------------------------------------------ refusals

OVERSIZED = [
    ("render", ["--res", "20000x20000"], "--res 20000x20000"),
    ("bake", ["--res", "20000x20000"], "--res 20000x20000"),
    ("preview", ["--res", "20000x20000"], "--res 20000x20000"),
    ("render", ["--res", "8x8", "--samples", "1000"], "--samples 1000"),
    ("bake", ["--res", "8x8", "--samples", "1000"], "--samples 1000"),
    ("render", ["--res", "64x64", "--samples", "2", "--light-samples", "100000"],
     "--light-samples 100000"),
    ("bake", ["--res", "64x64", "--filter-width", "1000"], "--filter-width 1000"),
]


@pytest.mark.parametrize("command, options, setting", OVERSIZED,
                         ids=[f"{c} {s}" for c, _, s in OVERSIZED])
def test_an_oversized_request_is_refused_naming_setting_estimate_and_memory(
        tmp_path, quad, command, options, setting):
    code, err, rss = run_limited(tmp_path, command, str(quad), *options)
    assert code == 1 and len(err) == 1, err
    what = "the reference render" if command == "render" else "the bake"
    needed = format_bytes(cli_estimate(command, quad, *options).peak)
    total = format_bytes(machine_memory().total)
    match = re.fullmatch(rf"lightspeed {command}: error: {re.escape(setting)}: {what} needs "
                         rf"about {re.escape(needed)}; this machine has {re.escape(total)} "
                         r"\((?P<available>[\d.]+) (?P<unit>[MG])iB available under its "
                         r"ulimit -v\)", err[0])
    assert match, err[0]
    available = float(match["available"]) * (GIB if match["unit"] == "G" else MIB)
    assert available <= LIMIT
    assert rss < GIB, "refused before allocating: the peak is the interpreter's and USD's"
    assert not list(tmp_path.glob("*.exr")) and not list(tmp_path.glob("*.lightspeed*"))


def test_ordinary_settings_pass_under_the_same_limit(tmp_path, quad):
    code, err, _ = run_limited(tmp_path, "bake", str(quad), "--res", "64x64", "--samples", "2",
                               "--out", str(tmp_path / "quad.lightspeed.usda"))
    assert code == 0, err
    code, err, _ = run_limited(tmp_path, "render", str(quad), "--res", "64x64", "--samples",
                               "2", "--out", str(tmp_path / "quad.exr"))
    assert code == 0, err


def test_the_render_delegate_refuses_an_oversized_bake(quad):
    from pxr import Usd

    from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
    from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
    from lightspeed.delegate.render_pass import AovBinding
    from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

    scene_delegate = UsdSceneDelegate(Usd.Stage.Open(str(quad)))
    delegate = LightspeedRenderDelegate({"lightspeed:resolution": (100000, 100000),
                                         "lightspeed:bakeInBackground": False})
    try:
        render_pass = delegate.create_render_pass(scene_delegate)
        with pytest.raises(MemoryLimitError) as refused:
            render_pass.execute([AovBinding(COLOR, RenderBuffer(COLOR))])
        assert refused.value.setting == "--res 100000x100000"
        assert refused.value.needed > machine_memory().available
        assert delegate.get_render_stats()["bake_error"] == str(refused.value)
    finally:
        scene_delegate.close()
        delegate.release()


# ------------------------------------------------------ which setting is named

TINY_MACHINE = MachineMemory(total=8 * GIB, available=1 * MIB)


def moving_grid(directory: Path, quads: int) -> Path:
    """A grid of ``quads`` x ``quads`` quads sliding under an open shutter."""
    path = directory / "moving.usda"
    stage = new_stage(path)
    camera = add_top_camera(stage, 2.0, (8, 8))
    camera.CreateShutterOpenAttr(-0.5)
    camera.CreateShutterCloseAttr(0.5)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Grid")
    n = quads
    points = [Gf.Vec3f(-2 + 4 * i / n, -2 + 4 * j / n, 0) for j in range(n + 1)
              for i in range(n + 1)]
    indices = [c for j in range(n) for i in range(n)
               for c in (j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1,
                         (j + 1) * (n + 1) + i)]
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * n * n))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(indices))
    attr = mesh.CreatePointsAttr()
    for t in (0.0, 1.0):
        attr.Set(Vt.Vec3fArray([Gf.Vec3f(p[0] + 0.1 * t, p[1], p[2]) for p in points]), t)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(1)
    add_light(stage, "distant", "/World/Sun", (0, 0, 5), angle=0.0, intensity=math.pi)
    stage.Save()
    return path


def named(estimate) -> str:
    with pytest.raises(MemoryLimitError) as refused:
        check_memory(estimate, TINY_MACHINE)
    return refused.value.setting


def test_the_setting_named_is_the_one_that_drives_the_estimate(tmp_path, quad):
    scene = sync_stage(str(quad), diagnostics=Diagnostics())
    assert named(estimate_bake_memory(scene, BakeSettings(resolution=(20000, 20000)))) \
        == "--res 20000x20000"
    assert named(estimate_bake_memory(scene, BakeSettings(resolution=(8, 8), samples=1000))) \
        == "--samples 1000"
    assert named(estimate_render_memory(scene, ReferenceSettings(
        resolution=(64, 64), samples=2, light_samples=100000))) == "--light-samples 100000"
    assert named(estimate_bake_memory(scene, BakeSettings(
        resolution=(64, 64), pixel_filter=PixelFilter("gaussian", 1000.0)))) \
        == "--filter-width 1000"
    # Nothing above its default: what is left to name is the stage itself.
    assert named(estimate_bake_memory(scene, BakeSettings(resolution=(8, 8), samples=1))) \
        == f"{scene.stage_path} (2 triangles)"


def test_a_resolution_from_the_stage_is_named_as_the_stages(tmp_path):
    big = sync_stage(str(quad_stage(tmp_path, resolution=(20000, 20000))),
                     diagnostics=Diagnostics())
    assert named(estimate_bake_memory(big, BakeSettings())) \
        == "the stage's resolution 20000x20000"


def test_motion_samples_are_named_when_moving_geometry_drives_the_estimate(tmp_path):
    # 200 x 200 quads: 80,000 moving triangles, one BVH of them per motion time.
    scene = sync_stage(str(moving_grid(tmp_path, 200)), motion_samples=16,
                       diagnostics=Diagnostics())
    assert len(scene.motion_times) == 16
    settings = BakeSettings(resolution=(8, 8), samples=4)
    assert named(estimate_bake_memory(scene, settings)) == "--motion-samples 16"
    assert named(estimate_render_memory(scene, settings)) == "--motion-samples 16"


def test_an_estimate_within_what_is_available_passes(quad):
    scene = sync_stage(str(quad), diagnostics=Diagnostics())
    estimate = estimate_bake_memory(scene, BakeSettings(resolution=(640, 360)))
    roomy = MachineMemory(total=8 * GIB, available=estimate.peak)
    assert check_memory(estimate, roomy) is estimate
    with pytest.raises(MemoryLimitError):
        check_memory(estimate, MachineMemory(total=8 * GIB, available=estimate.peak - 1))


def test_machine_memory_is_lowered_by_ulimit_v(tmp_path):
    code = ("from lightspeed.bake.memory_estimate import machine_memory\n"
            "m = machine_memory()\n"
            "print(m.total, m.available, m.limit)\n")
    limit = 2 * GIB

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, preexec_fn=cap, check=True).stdout.split()
    total, available, why = int(out[0]), int(out[1]), out[2:]
    assert total == machine_memory().total
    assert 0 < available < limit and why == ["ulimit", "-v"]


# ------------------------------------------------------------------ accuracy

@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("accuracy")
    return {"quad": quad_stage(folder),
            "oracle": oracle_shot(folder)}  # transparency, depth of field, motion blur


ACCURACY = [
    # (command, shot, options): each allocates 150 to 300 MiB
    ("render", "quad", ["--res", "256x256", "--samples", "2"]),
    ("bake", "quad", ["--res", "256x256", "--samples", "2", "--shading-rate", "0.25"]),
    ("bake", "oracle", ["--res", "320x192", "--samples", "2"]),
]
FACTOR = 2.0


@pytest.mark.parametrize("command, shot, options", ACCURACY,
                         ids=[f"{c} {s} {' '.join(o)}" for c, s, o in ACCURACY])
def test_the_estimate_is_within_a_factor_of_two_of_the_measured_peak(tmp_path, shots, command,
                                                                     shot, options):
    stage = shots[shot]
    small = ["--res", "8x8", "--samples", "1"]
    # Peak RSS of the command minus that of the same command on a tiny image:
    # the interpreter, USD and the modules cancel, the bake or render is left.
    peaks = {}
    for name, opts in (("small", small), ("large", options)):
        out = tmp_path / name
        target = ["--out", str(out / ("frame.exr" if command == "render" else "s.lightspeed.usda"))]
        code, err, rss = run_limited(tmp_path, command, str(stage), *opts, *target)
        assert code == 0, err
        peaks[name] = rss
    measured = peaks["large"] - peaks["small"]
    estimated = (cli_estimate(command, stage, *options).peak
                 - cli_estimate(command, stage, *small).peak)
    assert measured > 64 * MIB, "large enough that the measurement is the bake's"
    assert 1 / FACTOR <= estimated / measured <= FACTOR, (estimated / MIB, measured / MIB)
