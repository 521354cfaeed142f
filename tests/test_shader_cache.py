"""No silent waits: compiling a preview's shaders (issue 14, item 3).

On llvmpipe compiling is most of the wait before a preview's first image,
so it is measured, reported and kept:

* Mesa's on-disk shader cache is the source of truth for what was compiled
  from scratch: a second ``lightspeed preview`` of the same bake adds no
  entry to it (while the first added some), and reports so in ``--json``'s
  ``shaders`` key (``disk_cache.entries_added``);
* building the preview compiles every program the first image needs *and*
  draws each once in the state its passes draw it in (llvmpipe generates
  machine code at a program's first draw, per texture format): rendering
  the coarse level afterwards adds nothing to the cache;
* the second process that compiles alongside (`graph/program_warmer.py`)
  compiles exactly what the preview needs: a preview after it adds only the
  entries of the programs it was not given;
* the compile reports its progress - to the CLI's bar on a terminal, to
  ``open_preview``'s ``progress`` callable, to the render delegate's
  ``progress_listener`` and ``compile_progress``;
* with the cache off (``MESA_SHADER_CACHE_DISABLE``) or unwritable, a
  ``shader-cache`` warning says every preview compiles from scratch;
* the shadow lookup is a pass of its own: an edit that keeps a light's
  shadow state (its intensity) re-shades it without looking up again.

Every preview here runs in a process of its own, its environment's cache
folder a fresh temporary one (Mesa reads the variables once per process).
"""
from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from lightspeed.graph.gl_context import ShaderCacheStatus, shader_cache_entries, \
    shader_cache_status

from stage_factory import add_light, add_quad, add_top_camera, lambert_material, new_stage, \
    preview_material

RES = (48, 32)
SAMPLES = "1"
SHADE_PROGRAMS = 12  # tiny_shot's: three ambient terms, three materials x three lights
# The helper compiles them all alongside where there is a second core.
HELPER_PROGRAMS = SHADE_PROGRAMS if (os.cpu_count() or 1) > 1 else 0
CACHE_VARIABLES = ("MESA_SHADER_CACHE", "MESA_GLSL_CACHE", "MESA_DISK_CACHE")


def tiny_shot(directory: Path) -> Path:
    """Three materials lit by three lights of three types (twelve shade
    programs: enough that the preview starts its compile helper), one of
    them over the ground as a shadow caster."""
    path = directory / "tiny.usda"
    stage = new_stage(path)
    add_top_camera(stage, 4.0, RES)
    add_quad(stage, "/World/Ground", 1.6, material=lambert_material(stage, "/World/Looks/Ground"))
    add_quad(stage, "/World/Card", 0.5, z=0.8, center=(0.3, 0.2), material=preview_material(
        stage, "/World/Looks/Card", diffuseColor=(0.8, 0.3, 0.2), roughness=0.4))
    add_quad(stage, "/World/Tile", 0.4, z=0.05, center=(-0.8, -0.6), material=preview_material(
        stage, "/World/Looks/Tile", diffuseColor=(0.2, 0.5, 0.8), metallic=1.0, roughness=0.3))
    add_light(stage, "sphere", "/World/Lights/Key", translate=(1.0, 1.0, 3.0), intensity=20.0,
              radius=0.2)
    add_light(stage, "distant", "/World/Lights/Sun", rotate_xyz=(20.0, 10.0, 0.0),
              intensity=1.0)
    add_light(stage, "rect", "/World/Lights/Panel", translate=(-1.0, 0.5, 2.5), intensity=5.0,
              width=0.8, height=0.5)
    stage.GetRootLayer().Save()
    return path


def environment(cache: Path | None, **extra: str) -> dict[str, str]:
    """This process's environment with Mesa's cache in ``cache`` (None:
    Mesa's cache variables as the tests' environment has them dropped)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(CACHE_VARIABLES)}
    if cache is not None:
        env["MESA_SHADER_CACHE_DIR"] = str(cache)
    env.update(extra)
    return env


def lightspeed(*args: str, env: dict[str, str], cwd: Path) -> dict:
    """``lightspeed ARGS --json`` in a process of its own: its JSON object."""
    run = subprocess.run([sys.executable, "-c", "import sys; from lightspeed.cli import main; "
                          "sys.exit(main(sys.argv[1:]))", *args, "--json"],
                         cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def preview(shot: Path, cache: Path | None, *extra: str, **env: str) -> dict:
    return lightspeed("preview", str(shot), "--samples", SAMPLES, "--no-bake", *extra,
                      env=environment(cache, **env), cwd=shot.parent)


@pytest.fixture(scope="module", autouse=True)
def llvmpipe():
    """These tests measure Mesa's disk cache and llvmpipe's compiles."""
    import moderngl

    ctx = moderngl.create_context(standalone=True, backend="egl", require=430)
    renderer = ctx.info.get("GL_RENDERER", "")
    ctx.release()
    if "llvmpipe" not in renderer:
        pytest.skip(f"the preview runs on {renderer}, not llvmpipe: Mesa's shader cache and "
                    "llvmpipe's compile are what these tests measure")


@pytest.fixture(scope="module")
def shot(tmp_path_factory) -> Path:
    path = tiny_shot(tmp_path_factory.mktemp("shader_cache"))
    lightspeed("bake", str(path), "--samples", SAMPLES, env=environment(None), cwd=path.parent)
    return path


# ------------------------------------------------------------ the cache
def test_a_second_preview_of_the_same_bake_compiles_nothing(shot, tmp_path):
    cache = tmp_path / "cache"
    first = preview(shot, cache, "--level", "final")["shaders"]
    second = preview(shot, cache, "--level", "final")["shaders"]
    for report in (first, second):
        assert report["disk_cache"]["enabled"] and report["disk_cache"]["writable"]
        assert report["disk_cache"]["directory"] == str(cache / "mesa_shader_cache")
        assert report["programs_compiled"] >= SHADE_PROGRAMS + 3  # and sum, total, resolve
    # The first compiled from scratch (so this test can fail) ...
    assert first["disk_cache"]["entries_before"] == 0
    assert first["disk_cache"]["entries_added"] > first["programs_compiled"]
    assert first["compile_seconds"] > 0
    # ... the second found every program and its machine code in the cache.
    assert second["disk_cache"]["entries_before"] == first["disk_cache"]["entries_after"]
    assert second["disk_cache"]["entries_added"] == 0, second
    assert second["disk_cache"]["entries_after"] == shader_cache_entries(
        shader_cache_status({"MESA_SHADER_CACHE_DIR": str(cache)}))


FIRST_IMAGE_SCRIPT = textwrap.dedent('''
    import json, sys
    from lightspeed.cli import sync_shot, build_parser
    from lightspeed.graph.gl_context import shader_cache_entries
    from lightspeed.preview_command import open_preview
    from lightspeed.specialize.diagnostics import Diagnostics

    args = build_parser().parse_args(["preview", sys.argv[1], "--samples", sys.argv[2],
                                      "--no-bake"])
    session, report = open_preview(args, Diagnostics(), lambda phase, fraction: None, sync_shot)
    counts = {"opened": shader_cache_entries(settle=True)}
    with session:
        session.render_level("coarse")
        counts["coarse"] = shader_cache_entries(settle=True)
        for level in ("half", "pixel", "final"):
            session.render_level(level)
        counts["final"] = shader_cache_entries(settle=True)
        runs = session.graph.visibility_node.runs
        key = "/World/Lights/Key.inputs:intensity"
        shaded = len(session.graph.reshaded)
        session.set(key, 40.0)
        session.render_level("final")
        counts["intensity_reshaded"] = len(session.graph.reshaded) - shaded
        counts["intensity_lookups"] = session.graph.visibility_node.runs - runs
        counts["helper_programs"] = report["shaders"]["helper_programs"]
    print(json.dumps(counts))
''')


def test_opening_compiles_the_first_images_programs_and_their_machine_code(shot, tmp_path):
    """Rendering the coarse level after the session opened adds no cache
    entry: every program it draws was compiled *and* drawn in its real
    state (texture formats, blending) while the session opened.  Later
    levels compile only what they alone need (the shadow-visibility pass;
    here its program came from the helper, so not even that)."""
    run = subprocess.run([sys.executable, "-c", FIRST_IMAGE_SCRIPT, str(shot), SAMPLES],
                         cwd=shot.parent, env=environment(tmp_path / "cache"),
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    counts = json.loads(run.stdout.strip().splitlines()[-1])
    assert counts["helper_programs"] == HELPER_PROGRAMS
    assert counts["opened"] > 0
    assert counts["coarse"] == counts["opened"], counts
    # An intensity edit re-shades the light (every block, every level) but
    # looks nothing up in its shadow map again.
    assert counts["intensity_reshaded"] > 0
    assert counts["intensity_lookups"] == 0, counts


SPECS_SCRIPT = textwrap.dedent('''
    import json, sys
    from lightspeed.cli import sync_shot, build_parser
    from lightspeed.preview_command import open_preview
    from lightspeed.specialize.diagnostics import Diagnostics

    args = build_parser().parse_args(["preview", sys.argv[1], "--samples", sys.argv[2],
                                      "--no-bake"])
    session, _ = open_preview(args, Diagnostics(), lambda phase, fraction: None, sync_shot)
    with session:
        print(json.dumps([spec.to_json() for spec in session.graph.program_specs()]))
''')


def test_the_compile_helper_compiles_exactly_what_the_preview_needs(shot, tmp_path):
    """The helper, given a graph's program specs, fills a fresh cache; a
    preview then adds only what it compiled beyond them (the sum, resolve,
    shadow-map and display programs) - exactly what it adds beyond a cache
    that had none of them, less the helper's entries.  A spec that missed a
    texture format or the blending would cost the preview an entry more."""
    specs = subprocess.run([sys.executable, "-c", SPECS_SCRIPT, str(shot), SAMPLES],
                           cwd=shot.parent, env=environment(tmp_path / "elsewhere",
                                                            LIGHTSPEED_COMPILE_HELPER="0"),
                           capture_output=True, text=True, timeout=600)
    assert specs.returncode == 0, specs.stderr[-3000:]
    payload = specs.stdout.strip().splitlines()[-1]
    assert len(json.loads(payload)) == SHADE_PROGRAMS + 1  # and the visibility pass
    warmed = tmp_path / "warmed"
    helper = subprocess.run([sys.executable, "-m", "lightspeed.graph.program_warmer"],
                            input=payload + "\n", env=environment(warmed), capture_output=True,
                            text=True, timeout=600)
    assert helper.returncode == 0, helper.stderr[-3000:]
    assert helper.stdout.split().count("done") == SHADE_PROGRAMS + 1
    by_helper = shader_cache_entries(shader_cache_status({"MESA_SHADER_CACHE_DIR": str(warmed)}))
    assert by_helper > 0
    after_helper = preview(shot, warmed, "--level", "final", LIGHTSPEED_COMPILE_HELPER="0")
    from_nothing = preview(shot, tmp_path / "fresh", "--level", "final",
                           LIGHTSPEED_COMPILE_HELPER="0")
    assert after_helper["shaders"]["disk_cache"]["entries_added"] == \
        from_nothing["shaders"]["disk_cache"]["entries_added"] - by_helper


# ------------------------------------------------------------ progress
def test_the_compile_progress_reaches_the_command_lines_progress_bar(shot, tmp_path):
    """``lightspeed preview`` on a terminal draws its bar while compiling."""
    master, slave = pty.openpty()
    process = subprocess.Popen(
        [sys.executable, "-c", "import sys; from lightspeed.cli import main; "
         "sys.exit(main(sys.argv[1:]))", "preview", str(shot), "--samples", SAMPLES,
         "--no-bake", "--level", "coarse", "--out", str(tmp_path / "p.exr")],
        cwd=shot.parent, env=environment(tmp_path / "cache"), stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    seen = b""
    while True:
        ready, _, _ = select.select([master], [], [], 600)
        if not ready:
            break
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the process closed its end
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    assert process.wait(timeout=600) == 0
    bars = [line for line in seen.decode(errors="replace").split("\r") if
            line.startswith("compiling")]
    assert len(bars) >= 3, seen[-2000:]  # a bar that moves, not one line at the end
    assert bars[-1].rstrip().endswith("100.0%")


def test_open_preview_reports_each_program_as_it_compiles(shot):
    from lightspeed.cli import sync_shot, build_parser
    from lightspeed.preview_command import open_preview
    from lightspeed.specialize.diagnostics import Diagnostics

    heard: list[tuple[str, float]] = []
    args = build_parser().parse_args(["preview", str(shot), "--samples", SAMPLES, "--no-bake"])
    session, report = open_preview(args, Diagnostics(), lambda p, f: heard.append((p, f)),
                                   sync_shot)
    with session:
        compiled = [(p, f) for p, f in heard if p == "compiling"]
        fractions = [f for _, f in compiled]
        assert fractions == sorted(fractions) and fractions[-1] == 1.0
        assert len(set(fractions)) >= SHADE_PROGRAMS  # a step per program, at least
        assert report["shaders"]["programs_compiled"] == len(session.graph.log.records)


def test_the_render_delegate_keeps_and_forwards_its_install_compile(shot):
    from pxr import Usd

    from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
    from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
    from lightspeed.delegate.render_pass import AovBinding
    from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

    stage = Usd.Stage.Open(str(shot))
    scene_delegate = UsdSceneDelegate(stage, resolution=RES)
    delegate = LightspeedRenderDelegate({"lightspeed:samples": int(SAMPLES),
                                         "lightspeed:resolution": RES})
    assert delegate.compile_progress is None and delegate.progress_listener is None
    heard: list[tuple[str, float, int]] = []
    delegate.progress_listener = lambda p, f: heard.append((p, f, threading.get_ident()))
    render_pass = delegate.create_render_pass(scene_delegate)
    color = RenderBuffer(COLOR)
    try:
        deadline = time.perf_counter() + 600
        while not render_pass.is_converged() and time.perf_counter() < deadline:
            render_pass.execute([AovBinding(COLOR, color)])
            time.sleep(0.01)  # a bake may run in the background meanwhile
        assert render_pass.is_converged()
        assert heard and {who for _, _, who in heard} == {threading.get_ident()}
        fractions = [f for p, f, _ in heard if p == "compiling"]
        assert fractions[-1] == 1.0 and len(set(fractions)) > 2
        assert delegate.compile_progress == ("compiling", 1.0)  # kept after the compile
    finally:
        scene_delegate.close()
        delegate.release()


# ------------------------------------------------------------ cache off
def test_with_the_cache_off_the_preview_warns_that_it_compiles_from_scratch(shot):
    report = preview(shot, None, "--level", "coarse", MESA_SHADER_CACHE_DISABLE="true")
    warnings = [w for w in report["warnings"] if "compiles its shaders from scratch" in w]
    assert len(warnings) == 1, report["warnings"]
    assert warnings[0].startswith("Mesa shader cache: MESA_SHADER_CACHE_DISABLE=true")
    cache = report["shaders"]["disk_cache"]
    assert not cache["enabled"] and cache["entries_added"] is None
    assert report["shaders"]["helper_programs"] == 0  # nothing to share a compile through


def test_with_the_cache_on_there_is_no_warning(shot, tmp_path):
    report = preview(shot, tmp_path / "cache", "--level", "coarse")
    assert not [w for w in report["warnings"] if "shader" in w], report["warnings"]


def test_shader_cache_status_follows_mesas_rules(tmp_path):
    home = shader_cache_status({})
    assert home.usable and home.directory.endswith(os.path.join(".cache", "mesa_shader_cache"))
    assert shader_cache_status({"XDG_CACHE_HOME": str(tmp_path)}).directory == \
        str(tmp_path / "mesa_shader_cache")
    given = shader_cache_status({"MESA_SHADER_CACHE_DIR": str(tmp_path / "new" / "dir"),
                                 "XDG_CACHE_HOME": "/elsewhere",
                                 "MESA_SHADER_CACHE_MAX_SIZE": "64M"})
    assert given.usable and given.directory == str(tmp_path / "new" / "dir" /
                                                   "mesa_shader_cache")
    assert given.max_size == "64M" and shader_cache_entries(given) == 0  # not made yet
    for env in ({"MESA_SHADER_CACHE_DISABLE": "true"}, {"MESA_SHADER_CACHE_DISABLE": "1"},
                {"MESA_GLSL_CACHE_DISABLE": "yes"}):
        off = shader_cache_status(env)
        assert not off.enabled and not off.usable and off.directory is None
        assert next(iter(env)) in off.reason and shader_cache_entries(off) is None
    # MESA_SHADER_CACHE_DISABLE decides when set, even to false.
    assert shader_cache_status({"MESA_SHADER_CACHE_DISABLE": "false",
                                "MESA_GLSL_CACHE_DISABLE": "true"}).enabled
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    unwritable = shader_cache_status({"MESA_SHADER_CACHE_DIR": str(blocked / "cache")})
    assert unwritable.enabled and not unwritable.writable and not unwritable.usable
    assert "cannot be written" in unwritable.reason
    single = shader_cache_status({"MESA_DISK_CACHE_SINGLE_FILE": "1",
                                  "MESA_SHADER_CACHE_DIR": str(tmp_path)})
    assert single.layout == "single-file" and single.directory.endswith("mesa_shader_cache_sf")
    assert shader_cache_entries(single) is None  # one file: no entries to count
    assert isinstance(home, ShaderCacheStatus)


def test_the_preview_with_shadows_matches_itself_without_the_helper(shot, tmp_path):
    """The helper changes where programs are compiled, never an image."""
    with_helper = preview(shot, tmp_path / "a", "--level", "final",
                          "--out", str(tmp_path / "a.exr"))
    without = preview(shot, tmp_path / "b", "--level", "final", "--out", str(tmp_path / "b.exr"),
                      LIGHTSPEED_COMPILE_HELPER="0")
    assert with_helper["shaders"]["helper_programs"] == HELPER_PROGRAMS
    assert without["shaders"]["helper_programs"] == 0
    from lightspeed.bake.image_output import read_exr_parts

    a = read_exr_parts(str(tmp_path / "a.exr"))["beauty"]
    b = read_exr_parts(str(tmp_path / "b.exr"))["beauty"]
    for channel in "RGBA":
        np.testing.assert_array_equal(a[channel], b[channel])
    assert float(np.mean(a["R"])) > 0
