"""Outputs are whole or absent, a killed writer leaves nothing behind for
long, and a full disk is one line (bake/atomic_files.py).

Every writer - the bake layer and its assets, renders, display images,
render buffers - writes beside its destination under a name that says whose
it is (host and process id) and renames into place.  A writer killed with
SIGKILL leaves its temporary file; the next writer of the same file removes
it once that process is gone.  A full disk (a real one: a small tmpfs) gives
one `LightspeedError` naming the file and "no space left on device", and
the previous output stays intact.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from lightspeed.bake.atomic_files import atomic_write, sweep_orphans
from lightspeed.bake.bake_assets import bake_layer_path, read_bake, write_bake
from lightspeed.cli import main
from lightspeed.specialize.diagnostics import LightspeedError

from test_bake_assets import assert_same_bake, stage_path, synthetic_bake, \
    write_in_its_own_process

KILLED_LAYER_WRITE = """
import os, pickle, sys
from lightspeed.bake import atomic_files, bake_assets

real = bake_assets.write_bytes

def die(path, data):
    if not path.endswith(".tmp.usda"):  # an asset, not the layer
        return real(path, data)
    with open(path, "wb") as f:
        f.write(data[:len(data) // 2])
    os.kill(os.getpid(), 9)  # SIGKILL in the middle of the layer write

bake_assets.write_bytes = die
with open(sys.argv[1], "rb") as f:
    bake_assets.write_bake(pickle.load(f))
"""


def litter(directory: Path, name: str) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.startswith(f".{name}."))


def test_a_writer_killed_during_the_layer_write_leaves_litter_the_next_write_removes(tmp_path):
    path = stage_path(tmp_path)
    old, new = synthetic_bake(path, seed=1), synthetic_bake(path, seed=2)
    write_bake(old)
    run = write_in_its_own_process(tmp_path, KILLED_LAYER_WRITE, new)
    assert run.returncode == -signal.SIGKILL, run.stderr.decode()
    layer = Path(bake_layer_path(path))
    [orphan] = litter(tmp_path, layer.name)
    assert_same_bake(read_bake(str(layer)), old)  # the old layer is intact
    write_bake(new)
    assert litter(tmp_path, layer.name) == []
    assert_same_bake(read_bake(str(layer)), new)


def test_a_live_writers_temporary_file_is_left_alone(tmp_path):
    target = tmp_path / "render.exr"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        from lightspeed.bake import atomic_files

        live = tmp_path / f".render.exr.{atomic_files._HOST}-{sleeper.pid}.abc.tmp.exr"
        dead_pid = _a_dead_pid()
        dead = tmp_path / f".render.exr.{atomic_files._HOST}-{dead_pid}.def.tmp.exr"
        other_host = tmp_path / f".render.exr.elsewhere-{dead_pid}.ghi.tmp.exr"
        for file in (live, dead, other_host):
            file.write_bytes(b"partial")
        assert sweep_orphans(str(target)) == [dead.name]
        assert live.exists() and other_host.exists() and not dead.exists()
    finally:
        sleeper.kill()
        sleeper.wait()


def _a_dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_a_killed_render_leaves_no_litter_after_the_next_render(tmp_path, capsys):
    from bake_scenes import oracle_shot

    shot = oracle_shot(tmp_path, resolution=(8, 6))
    out = tmp_path / "out.exr"
    script = ("import os, sys\n"
              "from lightspeed.bake import atomic_files\n"
              "real = atomic_files.atomic_write\n"
              "def dying(path, write, **kw):\n"
              "    def half(temp):\n"
              "        open(temp, 'wb').write(b'half')\n"
              "        os.kill(os.getpid(), 9)\n"
              "    return real(path, half, **kw)\n"
              "atomic_files.atomic_write = dying\n"
              "from lightspeed.bake import image_output\n"
              "image_output.atomic_write = dying\n"
              "from lightspeed.cli import main\n"
              f"main(['render', {str(shot)!r}, '--samples', '1', '--out', {str(out)!r}])\n")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True)
    assert run.returncode == -signal.SIGKILL, run.stderr.decode()
    assert litter(tmp_path, out.name) and not out.exists()
    assert main(["render", str(shot), "--samples", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    assert out.exists() and litter(tmp_path, out.name) == []


# ---------------------------------------------------------------------------
# a full disk


@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs (a real file system that fills up)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip()}): a full disk "
                    "needs root")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def fill(directory: Path, leave: int = 0) -> None:
    """Fill the file system holding ``directory`` up to ``leave`` bytes."""
    stats = os.statvfs(directory)
    free = stats.f_bavail * stats.f_frsize
    with open(directory / f"filler-{uuid.uuid4().hex}", "wb") as f:
        with contextlib.suppress(OSError):
            f.write(b"\0" * max(0, free - leave))


def test_a_full_disk_during_the_layer_write_is_one_error_and_keeps_the_old_layer(
        tmp_path, small_disk):
    # The layer on the small disk, the bake's folder (a link) on the big one:
    # only the layer write runs out of room.
    path = str(small_disk / "shot.usda")
    assets = tmp_path / "assets"
    assets.mkdir()
    (small_disk / "shot.lightspeed").symlink_to(assets, target_is_directory=True)
    old = synthetic_bake(path, seed=1)
    write_bake(old)
    fill(small_disk)
    with pytest.raises(LightspeedError) as error:
        write_bake(synthetic_bake(path, seed=2, width=40, height=30))
    message = str(error.value)
    assert "no space left on device" in message and "\n" not in message
    assert error.value.where == bake_layer_path(path)
    assert_same_bake(read_bake(bake_layer_path(path)), old)
    assert litter(small_disk, "shot.lightspeed.usda") == []


def test_a_full_disk_during_the_assets_is_one_error_naming_the_bake_folder(small_disk):
    path = str(small_disk / "shot.usda")
    with pytest.raises(LightspeedError) as error:
        write_bake(synthetic_bake(path, seed=3, width=200, height=200))
    assert "no space left on device" in str(error.value)
    assert str(small_disk) in error.value.where


def test_a_render_onto_a_full_disk_prints_one_line(tmp_path, small_disk, capsys):
    from bake_scenes import oracle_shot

    shot = oracle_shot(tmp_path, resolution=(8, 6))
    fill(small_disk)
    code = main(["render", str(shot), "--samples", "1", "--out", str(small_disk / "a.exr")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and "no space left on device" in err[0] and "a.exr" in err[0]
    assert not (small_disk / "a.exr").exists() and litter(small_disk, "a.exr") == []


def test_a_directory_in_the_way_is_named(tmp_path):
    target = tmp_path / "out.png"
    target.mkdir()
    with pytest.raises(LightspeedError, match="is a directory") as error:
        atomic_write(str(target), lambda temp: Path(temp).write_bytes(b"x"), what="the image")
    assert error.value.where == str(target)
    assert np.array_equal(sorted(os.listdir(tmp_path)), ["out.png"])
