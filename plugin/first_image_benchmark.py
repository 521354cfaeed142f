"""How long the first preview image takes, with Mesa's shader cache off,
empty and warm (issue 14's measurement).

``python -m lightspeed.first_image_benchmark STAGE [--samples S] [--res WxH]
[--repeat N] [--json]`` runs ``lightspeed preview STAGE --no-bake --level
final --json`` in fresh processes - a preview process compiles its shaders
once, so every measurement needs its own - ``N`` times in each of three
states: ``MESA_SHADER_CACHE_DISABLE=true`` (every program compiled from
scratch), an empty ``MESA_SHADER_CACHE_DIR`` (the same, and the cache
filled), and that folder again (warm).  The stage must be baked with the
same settings first (``lightspeed bake``).  It reports the medians of the
seconds from the start of opening the bake to the first coarse image and to
the final level (the preview's ``phase_seconds`` plus its level times), the
process's wall time, the programs linked and the cache entries each run
added - the cache's own count of what was compiled from scratch.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Sequence

STATES = ("cache off", "cache empty", "cache warm")


def preview_once(stage: str, samples: int, resolution: str | None, env: dict[str, str],
                 image: str) -> dict:
    """One ``lightspeed preview`` process: its first-image seconds."""
    command = [sys.executable, "-m", "lightspeed.cli", "preview", stage, "--samples",
               str(samples), "--no-bake", "--level", "final", "--json", "--out", image]
    if resolution:
        command += ["--res", resolution]
    out = subprocess.run(command, env={**os.environ, **env}, capture_output=True, text=True)
    lines = out.stdout.strip().splitlines()
    report = json.loads(lines[-1]) if lines else {"ok": False, "error": out.stderr.strip()}
    if not report.get("ok"):
        raise SystemExit(f"lightspeed preview {stage}: {report.get('error')}")
    phases, levels = report["phase_seconds"], report["first_image_seconds"]
    opened = phases["bake"] + phases["open"]
    shaders = report.get("shaders", {})
    return {"coarse": opened + levels["coarse"], "final": opened + sum(levels.values()),
            "wall": report["seconds"], "programs": shaders.get("programs_compiled"),
            "entries_added": (shaders.get("disk_cache") or {}).get("entries_added")}


def measure(stage: str, samples: int = 2, resolution: str | None = None,
            repeat: int = 3) -> dict[str, dict]:
    """The three cache states, ``repeat`` runs each, interleaved."""
    runs: dict[str, list[dict]] = {state: [] for state in STATES}
    with tempfile.TemporaryDirectory(prefix="lightspeed-first-image-") as scratch:
        image = os.path.join(scratch, "preview.exr")
        for i in range(repeat):
            cache = os.path.join(scratch, f"mesa-cache-{i}")
            runs["cache off"].append(preview_once(
                stage, samples, resolution, {"MESA_SHADER_CACHE_DISABLE": "true"}, image))
            for state in ("cache empty", "cache warm"):
                runs[state].append(preview_once(
                    stage, samples, resolution, {"MESA_SHADER_CACHE_DIR": cache}, image))
    return {state: {"coarse_seconds": statistics.median(r["coarse"] for r in rows),
                    "final_seconds": statistics.median(r["final"] for r in rows),
                    "wall_seconds": statistics.median(r["wall"] for r in rows),
                    "programs": [r["programs"] for r in rows],
                    "entries_added": [r["entries_added"] for r in rows]}
            for state, rows in runs.items()}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lightspeed.first_image_benchmark",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("stage", help="a baked stage (lightspeed bake with these settings)")
    parser.add_argument("--samples", type=int, default=2, help="the bake's S (default 2)")
    parser.add_argument("--res", help="the bake's WxH (default: the stage's)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per state (default 3)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    result = measure(args.stage, args.samples, args.res, max(1, args.repeat))
    if args.json:
        print(json.dumps({"ok": True, "stage": args.stage, "states": result}))
        return 0
    for state, row in result.items():
        print(f"{state:12s} coarse {row['coarse_seconds']:6.2f} s  final "
              f"{row['final_seconds']:6.2f} s  wall {row['wall_seconds']:6.2f} s  programs "
              f"{row['programs']}  cache entries added {row['entries_added']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
