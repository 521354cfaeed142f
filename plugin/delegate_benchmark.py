"""What the render delegate adds to a light edit, measured.

Run it as ``python -m lightspeed.delegate_benchmark [options]``.  On the demo
shot (built into ``--out``) or ``--stage``, a `UsdSceneDelegate` and a render
delegate open the preview (baking, or finding a fresh bake, next to the
stage); then ``--edits`` times each, alternating:

* **through the delegate**: ``attr.Set()`` on the light's intensity with the
  Usd API, then one `execute` of the render pass (budget 0 ms: exactly one
  refinement level, the coarse one) - notice, dirty bits, sync, commit,
  shade, resolve and the colour buffer written;
* **through the graph**: `PreviewSession.set` on the same attribute path,
  then `render_level("coarse")` on the same session.

The target (the issue's): the delegate's median within 1.2x of the graph's.
Both paths read the image back, so the GPU has finished.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from typing import Sequence

from lightspeed.command_options import parse_positive_int, parse_resolution

TARGET_RATIO = 1.2
EDIT_FACTORS = (1.5, 1 / 1.5)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m lightspeed.delegate_benchmark",
        description="Time a light edit through the render delegate against the same edit "
                    "through the preview graph's API.")
    parser.add_argument("--out", default="lightspeed-delegate-benchmark",
                        help="folder for the demo shot and its bake")
    parser.add_argument("--stage", help="USD stage (default: build the demo shot in --out)")
    parser.add_argument("--light", default="/World/Lights/Key", help="light to edit")
    parser.add_argument("--res", type=parse_resolution, default=(640, 360), help="WxH")
    parser.add_argument("--samples", type=parse_positive_int, default=4, help="S x S samples")
    parser.add_argument("--edits", type=parse_positive_int, default=20,
                        help="edits through each path (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(options: argparse.Namespace) -> dict:
    from pxr import Usd

    from lightspeed.delegate.render_buffer import COLOR, RenderBuffer
    from lightspeed.delegate.render_delegate import LightspeedRenderDelegate
    from lightspeed.delegate.render_pass import AovBinding
    from lightspeed.delegate.usd_scene_delegate import UsdSceneDelegate

    os.makedirs(options.out, exist_ok=True)
    if options.stage:
        stage_path = options.stage
    else:
        from lightspeed.demo_stage import build_demo_stage

        stage_path = str(build_demo_stage(options.out))
    stage = Usd.Stage.Open(stage_path)
    scene = UsdSceneDelegate(stage, resolution=options.res,
                             motion_samples=options.samples ** 2)
    delegate = LightspeedRenderDelegate({"lightspeed:samples": options.samples,
                                         "lightspeed:resolution": options.res,
                                         "lightspeed:bakeInBackground": False,
                                         "lightspeed:budgetMs": 0.0})
    try:
        render_pass = delegate.create_render_pass(scene)
        color = RenderBuffer(COLOR)
        bindings = [AovBinding(COLOR, color)]
        clock = time.perf_counter()
        while not render_pass.is_converged():
            render_pass.execute(bindings)
        first_image = time.perf_counter() - clock
        session = delegate.session
        attribute = stage.GetAttributeAtPath(f"{options.light}.inputs:intensity")
        if not attribute:
            raise SystemExit(f"{options.light}.inputs:intensity: no such attribute")
        path = str(attribute.GetPath())
        base = float(attribute.Get())
        through_delegate, through_graph = [], []
        for i in range(options.edits + 1):  # edit 0 moves the light out of the base: warm-up
            # Every edit a new value: an unchanged one would re-shade nothing.
            value = base * EDIT_FACTORS[i % 2] * (1.0 + 0.01 * i)
            clock = time.perf_counter()
            attribute.Set(value)
            render_pass.execute(bindings)
            seconds = time.perf_counter() - clock
            assert render_pass.level == "coarse"
            if i:
                through_delegate.append(seconds)
            while not render_pass.is_converged():
                render_pass.execute(bindings)
            value = base * EDIT_FACTORS[(i + 1) % 2] * (1.0 + 0.01 * i)
            clock = time.perf_counter()
            session.set(path, value)
            session.render_level("coarse")
            seconds = time.perf_counter() - clock
            if i:
                through_graph.append(seconds)
            attribute.Set(value)  # the stage agrees with the session again
            while not render_pass.is_converged():
                render_pass.execute(bindings)
        report = {
            "stage": os.path.abspath(stage_path), "light": options.light,
            "resolution": list(options.res), "samples": options.samples,
            "gl_renderer": session.graph.renderer,
            "bakes": delegate.get_render_stats()["bakes"], "first_image_seconds": first_image,
            "delegate_ms": {"median": 1000 * statistics.median(through_delegate),
                            "max": 1000 * max(through_delegate)},
            "graph_ms": {"median": 1000 * statistics.median(through_graph),
                         "max": 1000 * max(through_graph)},
            "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()}}
        report["ratio"] = report["delegate_ms"]["median"] / report["graph_ms"]["median"]
        report["target_met"] = report["ratio"] <= TARGET_RATIO
        return report
    finally:
        scene.close()
        delegate.release()


def main(argv: Sequence[str] | None = None) -> int:
    options = build_parser().parse_args(argv)
    report = run(options)
    if options.json:
        print(json.dumps(report))
    else:
        print(f"delegate benchmark: {report['stage']} ({report['resolution'][0]}x"
              f"{report['resolution'][1]}, {report['samples']}x{report['samples']} samples) "
              f"on {report['gl_renderer']}")
        print(f"  attr.Set() -> coarse image, median over {options.edits} edits of "
              f"{report['light']}: delegate {report['delegate_ms']['median']:.1f} ms, graph "
              f"{report['graph_ms']['median']:.1f} ms: {report['ratio']:.2f}x (target <= "
              f"{TARGET_RATIO}x: {'met' if report['target_met'] else 'NOT MET'})")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
