"""Non-finite input, found where it was authored.

A NaN or Inf in an attribute is rejected at sync with an `InputError` that
names the attribute holding it (issue 8: "NaN and Inf in attributes,
rejected with a clear error"), never rendered: one NaN point poisons a BVH,
one NaN roughness a whole material's pixels.  Most checks sit beside the
code that reads each attribute (`primvar_sync.check_finite` for arrays, the
camera's and implicit gprims' own readers); this module holds the two that
several readers share:

* `non_finite_xform_op` - a world transform that is not finite came from
  some xform op on the prim *or an ancestor*; the error names that op, not
  the prim whose matrix happened to be computed first;
* `check_finite_value` - any plain value (a float, a tuple, a matrix, an
  array: what `material_sync.plain_value` returns) that must be finite.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable

import numpy as np

from lightspeed.specialize.diagnostics import InputError

if TYPE_CHECKING:  # the value checks serve hosts without USD too
    from pxr import Usd


def _numeric(value: Any) -> np.ndarray | None:
    """``value`` as a float array, None when it is not numeric."""
    if value is None or isinstance(value, (str, bytes, bool)):
        return None
    if hasattr(value, "GetReal") and hasattr(value, "GetImaginary"):  # Gf quaternions
        value = (value.GetReal(), *value.GetImaginary())
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return array


def is_finite_value(value: Any) -> bool:
    """True unless ``value`` is numeric and holds NaN or Inf."""
    array = _numeric(value)
    return array is None or bool(np.all(np.isfinite(array)))


def check_finite_value(value: Any, name: str, where: str) -> None:
    """Raise `InputError` at ``where`` when the plain value ``value`` of
    attribute ``name`` holds NaN or Inf."""
    if not is_finite_value(value):
        shown = value if np.size(_numeric(value)) <= 16 else "an array holding NaN or Inf"
        raise InputError(f"{name} is not finite ({shown})", where=where)


def non_finite_xform_op(prim: Usd.Prim, times: Iterable[float]) -> tuple[str, Any] | None:
    """The first xform op (attribute path and value) on ``prim`` or one of
    its ancestors whose value at one of ``times`` is not finite, nearest
    the prim first; None when every op is finite (the matrix overflowed)."""
    from pxr import Usd, UsdGeom

    times = [Usd.TimeCode(t) for t in times]
    current = prim
    while current and current.IsValid() and not current.IsPseudoRoot():
        xformable = UsdGeom.Xformable(current)
        if xformable:
            for op in xformable.GetOrderedXformOps():
                for time in times:
                    value = op.Get(time)
                    if not is_finite_value(value):
                        return str(op.GetAttr().GetPath()), value
        current = current.GetParent()
    return None


def non_finite_transform_error(prim: Usd.Prim, times: Iterable[float], what: str) -> InputError:
    """The error for a non-finite world transform of ``prim`` (``what``
    names the thing placed: "world transform", "camera transform"): at the
    op that holds the NaN or Inf, else at the prim's ``xformOpOrder``."""
    path = str(prim.GetPath())
    found = non_finite_xform_op(prim, times)
    if found is None:
        return InputError(f"{what} is not finite (its xform ops overflow)",
                          where=f"{path}.xformOpOrder")
    op_path, value = found
    placed = "" if op_path.startswith(f"{path}.") else f"; it places {path}"
    return InputError(f"xform op is not finite ({value}){placed}", where=op_path)
