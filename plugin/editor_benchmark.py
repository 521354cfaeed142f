"""The light editor's responsiveness, measured (issue 7's targets).

Run it under an X server: ``xvfb-run -a python -m lightspeed.editor_benchmark
[options]``.  It opens `lightspeed view`'s window on the demo shot (built into
``--out``) or ``--stage``, waits for the preview to converge, then drags the
key light's intensity slider as an artist would - pressed, ``--steps`` moves
``--interval`` ms apart, released - and measures:

* **slider to coarse image**: from each move (`QSlider.setValue`) to the
  first viewport paint after it, which shows the coarse level of that edit;
* **UI thread blocking**: every render-pass execution runs on the UI thread
  (Qt's GL context is current there); the longest ones, while levels refine
  after the drag, are how long the window cannot answer input.

Targets: slider to coarse image <= 100 ms; no execution > 50 ms.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Sequence

from lightspeed.command_options import parse_positive_int, parse_resolution

SLIDER_TARGET_S = 0.100
BLOCK_TARGET_S = 0.050


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m lightspeed.editor_benchmark",
                                     description="Time the light editor's slider and UI thread.")
    parser.add_argument("--out", default="lightspeed-editor-benchmark")
    parser.add_argument("--stage", help="USD stage (default: the demo shot in --out)")
    parser.add_argument("--light", default="/World/Lights/Key")
    parser.add_argument("--res", type=parse_resolution, default=(640, 360))
    parser.add_argument("--samples", type=parse_positive_int, default=4)
    parser.add_argument("--steps", type=parse_positive_int, default=20)
    parser.add_argument("--interval", type=float, default=60.0, help="ms between moves")
    parser.add_argument("--json", action="store_true")
    return parser


def run(options: argparse.Namespace) -> dict:
    from lightspeed.light_editor import build_editor, require_qt, set_default_surface_format

    QtCore, _, QtWidgets = require_qt()
    os.makedirs(options.out, exist_ok=True)
    stage = options.stage
    if not stage:
        from lightspeed.demo_stage import build_demo_stage

        stage = str(build_demo_stage(options.out))
    set_default_surface_format()
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    window = build_editor(stage, resolution=options.res, samples=options.samples)
    window.resize(1400, 800)
    window.show()
    viewport = window.viewport
    paints: list[tuple[float, str, int]] = []
    viewport.frame_shown.connect(
        lambda level, version: paints.append((time.perf_counter(), level, version)))

    def converge() -> None:
        while not (viewport.render_pass is not None and viewport.render_pass.is_converged()):
            app.processEvents()
            time.sleep(0.001)

    clock = time.perf_counter()
    converge()
    first_image = time.perf_counter() - clock
    window.select_light(options.light)
    slider = window.panel.findChild(QtWidgets.QSlider, "field:inputs:intensity")
    latencies = []
    viewport.tick_seconds.clear()
    slider.sliderPressed.emit()
    start = slider.value()
    for step in range(options.steps):
        version = viewport.delegate.session.graph.version
        moved = time.perf_counter()
        slider.setValue(start + 5 * (step + 1) if start < 900 else start - 5 * (step + 1))
        # The first paint of this edit: a graph version after the move's.
        while not paints or paints[-1][2] <= version or paints[-1][0] < moved:
            app.processEvents()
        assert paints[-1][1] == "coarse", paints[-1]
        latencies.append(paints[-1][0] - moved)
        until = moved + options.interval / 1000.0
        while time.perf_counter() < until:  # the artist's hand between moves
            app.processEvents()
    slider.sliderReleased.emit()
    converge()
    blocks = sorted(viewport.tick_seconds)
    report = {
        "stage": os.path.abspath(stage), "resolution": list(options.res),
        "samples": options.samples, "gl_renderer": viewport.delegate.session.graph.renderer,
        "first_image_seconds": first_image, "steps": options.steps,
        "slider_to_coarse_ms": {"median": 1000 * statistics.median(latencies),
                                "max": 1000 * max(latencies)},
        "ui_block_ms": {"max": 1000 * blocks[-1],
                        "p95": 1000 * blocks[int(0.95 * (len(blocks) - 1))],
                        "executions": len(blocks),
                        "over_50ms": sum(b > BLOCK_TARGET_S for b in blocks)}}
    report["targets_met"] = {
        "slider_to_coarse": report["slider_to_coarse_ms"]["median"] / 1000 <= SLIDER_TARGET_S,
        "ui_block": blocks[-1] <= BLOCK_TARGET_S}
    window.close()
    return report


def main(argv: Sequence[str] | None = None) -> int:
    options = build_parser().parse_args(argv)
    report = run(options)
    if options.json:
        print(json.dumps(report))
    else:
        s, b = report["slider_to_coarse_ms"], report["ui_block_ms"]
        print(f"editor benchmark: {report['stage']} {report['resolution']} on "
              f"{report['gl_renderer']}")
        print(f"  slider move -> coarse image: median {s['median']:.1f} ms, max {s['max']:.1f} "
              f"ms (target <= {1000 * SLIDER_TARGET_S:.0f} ms)")
        print(f"  UI thread per execution: max {b['max']:.1f} ms, p95 {b['p95']:.1f} ms, "
              f"{b['over_50ms']} of {b['executions']} over 50 ms")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
