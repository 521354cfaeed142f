"""Fidelity of an image against a reference: the numbers behind `lightspeed compare`.

A preview trades accuracy for speed (coarser shading rates, fewer samples,
shadow maps instead of ray-traced shadows), and the user needs to know what
the trade cost.  The paper reports its previews against the final frame as
an error heat map "in percentage of max pixel value" (Figs. 7-2 and 7-3);
this module computes that metric and the ones a pipeline gates on:

* ``mean_abs_error_percent`` and ``max_abs_error_percent``: |image -
  reference| over pixels and RGB channels, in percent of the reference's
  max pixel value (the max over its pixels and RGB channels), the mean and
  the max (the paper's Fig. 7-2 metric);
* ``relative_mse``: sum((image - reference)^2) / sum(reference^2);
* ``fraction_over_1_255``: the fraction of pixels whose largest channel
  difference exceeds 1/255, absolute on the linear values (`idiff`'s
  failing pixels at its ``-fail 0.004``-style threshold);
* ``flip``: the mean HDR-FLIP error (NVIDIA's perceptual metric, the
  optional ``flip-evaluator`` package), None where it is not available.

Only RGB is compared; alpha is ignored.  A NaN or infinite pixel in the image
under test is never dropped: it is counted (``non_finite_pixels``) and it
fails every metric - its error is infinite, so the means, the max, the
relative MSE and FLIP are infinite and it counts over 1/255.  A reference
must be finite.  A reference whose max is not positive (all black)
normalises the percentages by 1.0 instead, and one of zero energy
(sum(reference^2) = 0) the relative MSE by 1.0: nothing is divided by zero.

The functions on arrays use numpy only (FLIP aside); `read_exr_rgb` and
`cmd_compare` read EXRs and report through the CLI's conventions.
"""
from __future__ import annotations

import importlib.util
import os

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError, LightspeedError

# idiff's default-style failure threshold: one 8-bit code value, on linear values.
ONE_CODE_VALUE = 1.0 / 255.0
# The heat map's full scale: 10% of the reference max is white; above it clips.
HEATMAP_FULL_SCALE_PERCENT = 10.0
# (fraction of full scale, sRGB 8-bit colour): a perceptual ramp that gets brighter throughout.
HEATMAP_RAMP = ((0.0, (0, 0, 0)), (0.25, (0, 0, 255)), (0.5, (255, 0, 0)),
                (0.75, (255, 255, 0)), (1.0, (255, 255, 255)))
NON_FINITE_COLOUR = (255, 0, 255)
# HDR-FLIP derives its exposure range from the reference's luminance; below
# about float32 epsilon (1.19e-7) that range is reversed and flip-evaluator
# exits the whole process ("Start exposure must be smaller than stop
# exposure!").  Darker references get no FLIP, with a margin.
FLIP_MIN_LUMINANCE = 1e-6
REC709_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # FLIP's linearRGB2Luminance


# ----------------------------------------------------------------- metrics

def image_error(image: np.ndarray, reference: np.ndarray) -> dict:
    """The fidelity metrics of ``image`` against ``reference`` (module
    docstring): image, reference: (h, w, c) float arrays, c >= 3 (RGB used;
    alpha ignored), of the same size; the reference finite (ValueError
    otherwise)."""
    test, ref = _rgb_pair(image, reference)
    _require_finite_reference(ref)
    bad = non_finite_pixels(test)
    reference_max = float(ref.max())
    difference = np.abs(test - ref)
    difference[bad] = np.inf
    scale = _percent_scale(reference_max)
    per_pixel = difference.max(axis=-1)
    squared = np.inf if bad.any() else float(np.sum(np.square(test - ref)))
    energy = float(np.sum(np.square(ref)))
    return {
        "mean_abs_error_percent": float(difference.mean()) * scale,
        "max_abs_error_percent": float(per_pixel.max()) * scale,
        "relative_mse": squared / (energy if energy > 0 else 1.0),
        "fraction_over_1_255": float(np.count_nonzero(per_pixel > ONE_CODE_VALUE)) / bad.size,
        "flip": _mean_flip(test, ref, bad),
        "pixels": int(bad.size),
        "non_finite_pixels": int(np.count_nonzero(bad)),
        "reference_max": reference_max,
    }


def error_heatmap(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """A (h, w, 3) uint8 heat map of each pixel's largest RGB channel
    |image - reference|, in percent of the reference's max pixel value (of
    1.0 when that max is not positive).

    Colour scale, piecewise linear over a fixed 0..10% of the reference max
    and clipped above: black 0%, blue 2.5%, red 5%, yellow 7.5%, white 10% or
    more.  A pixel that is NaN or infinite in either image is magenta
    (255, 0, 255).
    """
    test, ref = _rgb_pair(image, reference)
    ref_finite = ~non_finite_pixels(ref)
    bad = non_finite_pixels(test) | ~ref_finite
    reference_max = float(ref[ref_finite].max()) if ref_finite.any() else 0.0
    with np.errstate(invalid="ignore"):
        percent = np.abs(test - ref).max(axis=-1) * _percent_scale(reference_max)
    level = np.clip(np.nan_to_num(percent / HEATMAP_FULL_SCALE_PERCENT, posinf=1.0), 0.0, 1.0)
    stops = np.array([s for s, _ in HEATMAP_RAMP])
    colours = np.array([c for _, c in HEATMAP_RAMP], np.float64)
    heat = np.stack([np.interp(level, stops, colours[:, i]) for i in range(3)], axis=-1)
    heat = np.rint(heat).astype(np.uint8)
    heat[bad] = NON_FINITE_COLOUR
    return heat


def non_finite_pixels(rgb: np.ndarray) -> np.ndarray:
    """(h, w) bool: the pixels with a NaN or infinite value in any of the
    channels of (h, w, c) ``rgb``."""
    return ~np.isfinite(rgb).all(axis=-1)


def first_pixel(mask: np.ndarray) -> tuple[int, int] | None:
    """(x, y) of the first True pixel of (h, w) ``mask`` in scanline order,
    None when there is none."""
    if not mask.any():
        return None
    y, x = np.unravel_index(int(np.argmax(mask)), mask.shape)
    return int(x), int(y)


def flip_available() -> bool:
    """Whether the optional flip-evaluator package is installed."""
    return importlib.util.find_spec("flip_evaluator") is not None


def flip_defined(reference: np.ndarray) -> bool:
    """Whether HDR-FLIP's automatic exposure range is defined for this
    reference: its brightest pixel's luminance (negatives clamped) must reach
    `FLIP_MIN_LUMINANCE`."""
    luminance = np.maximum(np.asarray(reference, np.float64)[..., :3], 0.0) @ REC709_LUMINANCE
    return bool(luminance.size) and float(luminance.max()) >= FLIP_MIN_LUMINANCE


def _mean_flip(test: np.ndarray, ref: np.ndarray, bad: np.ndarray) -> float | None:
    if not flip_available() or not flip_defined(ref):
        return None
    if bad.any():
        return float("inf")
    return flip_mean_error(test, ref)


def flip_mean_error(result: np.ndarray, baseline: np.ndarray) -> float:
    """Mean HDR-FLIP error of ``result`` against ``baseline`` (linear RGB).
    ValueError where HDR-FLIP is undefined (a reference darker than
    `FLIP_MIN_LUMINANCE`: flip-evaluator would end the process)."""
    if not flip_defined(baseline):
        raise ValueError("HDR-FLIP is undefined for a black (or nearly black) reference")
    try:
        import flip_evaluator
    except ImportError:
        raise RuntimeError("a FLIP threshold needs the flip-evaluator package "
                           "(pip install flip-evaluator)") from None
    reference = np.ascontiguousarray(np.maximum(baseline[..., :3], 0.0), np.float32)
    test = np.ascontiguousarray(np.maximum(result[..., :3], 0.0), np.float32)
    _, mean, _ = flip_evaluator.evaluate(reference, test, "HDR", applyMagma=False)
    return float(mean)


def _rgb_pair(image: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    test, ref = _rgb(image, "image"), _rgb(reference, "reference")
    if test.shape != ref.shape:
        raise ValueError(f"the image is {_size(test)}, the reference {_size(ref)}")
    if test.size == 0:
        raise ValueError("the images have no pixels")
    return test, ref


def _rgb(array: np.ndarray, what: str) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim != 3 or array.shape[-1] < 3:
        raise ValueError(f"the {what} must be (h, w, c) with c >= 3, not {array.shape}")
    return array[..., :3].astype(np.float64)


def _require_finite_reference(ref: np.ndarray) -> None:
    bad = non_finite_pixels(ref)
    if bad.any():
        x, y = first_pixel(bad)
        raise ValueError(f"the reference has {np.count_nonzero(bad)} NaN or infinite pixels, "
                         f"the first at x={x}, y={y}")


def _percent_scale(reference_max: float) -> float:
    """Percent of the reference max per unit of error (of 1.0 for a black
    reference)."""
    return 100.0 / (reference_max if reference_max > 0 else 1.0)


def _size(rgb: np.ndarray) -> str:
    return f"{rgb.shape[1]}x{rgb.shape[0]}"


# ------------------------------------------------------------------- files

def read_exr_rgba(path: str) -> np.ndarray:
    """An EXR's RGBA (or Y) channels as (h, w, c) float32: of a multi-part EXR
    (``lightspeed render``'s), those of the part ``beauty``, else of the first
    part that has them."""
    import OpenEXR

    seen: list[str] = []
    with OpenEXR.File(path) as f:  # the channels live only while the file is open
        for part in sorted(f.parts, key=lambda p: p.name() != "beauty"):  # stable: file order
            channels = {name: np.array(c.pixels) for name, c in part.channels.items()}
            for names in (("R", "G", "B", "A"), ("R", "G", "B"), ("Y",)):
                if all(n in channels for n in names):
                    return np.stack([channels[n].astype(np.float32) for n in names], -1)
            for name in ("RGBA", "RGB"):
                if name in channels:
                    return channels[name].astype(np.float32)
            seen += channels
    raise ValueError(f"{path}: no R, G, B (A) or Y channels (has {', '.join(seen)})")



def read_exr_rgb(path: str) -> np.ndarray:
    """An EXR's colour as (h, w, 3 or 4) float32 (RGB, with A when it has
    one); of a multi-part EXR such as ``lightspeed render``'s and
    ``lightspeed preview``'s, the part ``beauty``, else the first part with
    colour channels.  InputError naming the file when it is missing, not an
    EXR, or has no R, G, B channels."""
    if not os.path.isfile(path):
        raise InputError("no such EXR file", where=path)
    try:
        rgba = read_exr_rgba(path)
    except ValueError as exc:
        raise InputError(str(exc).removeprefix(f"{path}: "), where=path) from None
    except (RuntimeError, OSError) as exc:
        raise InputError(f"not an EXR file OpenEXR can read ({exc})", where=path) from None
    if rgba.shape[-1] < 3:
        raise InputError("no R, G, B channels (only luminance Y)", where=path)
    return rgba


# ----------------------------------------------------------------- command

def cmd_compare(args, diagnostics: Diagnostics, progress) -> dict:
    """``lightspeed compare IMAGE REFERENCE [--heatmap PNG]``: the metrics of
    `image_error` (infinite values as null: JSON has no infinity), where the
    image's first NaN/Inf pixel is, and the heat map of `error_heatmap`."""
    progress("reading", 0.0)
    image = read_exr_rgb(args.image)
    progress("reading", 0.5)
    reference = read_exr_rgb(args.reference)
    progress("reading", 1.0)
    if image.shape[:2] != reference.shape[:2]:
        raise LightspeedError(f"is {_size(image)} but the reference {args.reference} is "
                              f"{_size(reference)}", where=args.image)
    bad_reference = non_finite_pixels(reference[..., :3])
    if bad_reference.any():
        x, y = first_pixel(bad_reference)
        raise InputError(f"the reference has {np.count_nonzero(bad_reference)} NaN or infinite "
                         f"pixels, the first at x={x}, y={y}", where=args.reference)

    progress("metrics", 0.0)
    metrics = image_error(image, reference)
    first_bad = first_pixel(non_finite_pixels(image[..., :3]))
    if first_bad is not None:
        diagnostics.warn("non-finite-pixels", args.image,
                         f"{metrics['non_finite_pixels']} NaN or infinite pixels, the first at "
                         f"x={first_bad[0]}, y={first_bad[1]}: counted as failing")
    if metrics["reference_max"] <= 0:
        diagnostics.warn("black-reference", args.reference,
                         "the reference's max pixel value is not positive: error percentages "
                         "are of 1.0 instead")
    if metrics["flip"] is None and not flip_available():
        diagnostics.warn("no-flip", "flip-evaluator",
                         "not installed, no FLIP (pip install flip-evaluator)")
    elif metrics["flip"] is None:
        diagnostics.warn("no-flip", args.reference,
                         "too dark for HDR-FLIP's exposure range (luminance below "
                         f"{FLIP_MIN_LUMINANCE:g}), no FLIP")
    progress("metrics", 1.0)

    outputs = []
    if args.heatmap:
        from PIL import Image

        from lightspeed.bake.image_output import atomic_write

        heat = error_heatmap(image, reference)
        atomic_write(args.heatmap, lambda temp: Image.fromarray(heat).save(temp, format="PNG"))
        outputs.append(os.path.abspath(args.heatmap))

    height, width = image.shape[:2]
    result = {key: (None if isinstance(value, float) and not np.isfinite(value) else value)
              for key, value in metrics.items()}
    result.update({
        "image": os.path.abspath(args.image),
        "reference": os.path.abspath(args.reference),
        "resolution": [width, height],
        "finite": first_bad is None,
        "first_non_finite_pixel": list(first_bad) if first_bad is not None else None,
        "heatmap": outputs[0] if outputs else None,
        "heatmap_full_scale_percent": HEATMAP_FULL_SCALE_PERCENT,
        "outputs": outputs,
    })
    result["_text"] = metrics_table(metrics, args.image, args.reference, (width, height))
    return result


def metrics_table(metrics: dict, image: str, reference: str, size: tuple[int, int]) -> str:
    """The metrics as the small table `lightspeed compare` prints."""
    over = round(metrics["fraction_over_1_255"] * metrics["pixels"])
    flip = ("n/a" if metrics["flip"] is None else f"{metrics['flip']:.4f}")
    rows = [
        ("mean abs error", f"{metrics['mean_abs_error_percent']:.4f} % of reference max"),
        ("max abs error", f"{metrics['max_abs_error_percent']:.4f} % of reference max"),
        ("relative MSE", f"{metrics['relative_mse']:.4e}"),
        ("pixels over 1/255", f"{metrics['fraction_over_1_255'] * 100:.3f} % "
                              f"({over} of {metrics['pixels']})"),
        ("mean HDR-FLIP", flip),
        ("NaN/Inf pixels", f"{metrics['non_finite_pixels']}"),
    ]
    lines = [f"{image} against {reference}: {size[0]}x{size[1]}, reference max "
             f"{metrics['reference_max']:.6g}"]
    lines += [f"  {name:<19s} {value}" for name, value in rows]
    return "\n".join(lines)
