"""Opening a stage and checking that it composed.

A USD stage is the composition of a root layer with its sublayers,
references, payloads and other arcs.  USD opens a stage even when some of
those are broken; it only prints warnings and records composition errors.  A
lighting preview of a stage that silently lost a layer is worse than no
preview, so this module turns those records into decisions:

* missing or unreadable **sublayers** are errors: a sublayer usually carries
  a whole department's opinions (shading, lighting, animation);
* a **reference or payload** whose file is missing or corrupt is an error
  too: the asset it brings in would silently vanish from the bake;
* a reference or payload to a ``.mtlx`` document, which usd-core cannot
  read (it has no usdMtlx plugin), is replaced through the session layer by
  the document's translation into UsdShade prims before the checks
  (`mtlx_documents`); each replacement is a ``materialx-document`` warning
  naming the prim and the document, and a document that is missing or does
  not parse is an error naming it;
* a reference to a file that exists but has no file-format plugin in this
  USD build, an unresolved prim path inside an existing file, and every
  other composition problem (arc cycles, permissions, inconsistent types...)
  are warnings naming the prim: USD composes the rest of the stage and so
  does the preview.
"""

from __future__ import annotations

import os
import re

from pxr import Pcp, Tf, Usd

from lightspeed.specialize.diagnostics import Diagnostics, InputError

from .mtlx_documents import is_substituted, report_substitutions, substitute_mtlx_documents

_ASSET = re.compile(r"@([^@]+)@")


def open_stage(path: str | os.PathLike[str], diagnostics: Diagnostics | None = None) -> Usd.Stage:
    """Open the stage at ``path`` with every payload loaded.

    Raises `InputError` naming the file when it is missing, is not a file, or
    cannot be parsed, and for the composition errors listed in the module
    docstring; other composition problems become warnings in ``diagnostics``.
    ``.mtlx`` documents the stage references are composed from their
    translation (`substitute_mtlx_documents`), authored on the session layer.
    """
    name = os.fspath(path)
    if "://" not in name:  # plain files; leave resolver URIs to Ar
        if not os.path.exists(name):
            raise InputError("stage file does not exist", where=name)
        if not os.path.isfile(name):
            raise InputError("stage path is not a file", where=name)
        if not os.access(name, os.R_OK):
            raise InputError("stage file is not readable (permission denied)", where=name)
    try:
        stage = Usd.Stage.Open(name, Usd.Stage.LoadAll)
    except Tf.ErrorException as error:
        raise InputError(f"cannot read layer: {_tf_reason(error)}", where=name) from None
    if stage is None:
        raise InputError("cannot read layer", where=name)
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    substitute_mtlx_documents(stage, diagnostics)
    check_composition(stage, diagnostics)
    return stage


def stage_name(stage: Usd.Stage) -> str:
    """The file a stage was opened from (its root layer), for messages."""
    layer = stage.GetRootLayer()
    return layer.realPath or layer.identifier


def check_composition(stage: Usd.Stage, diagnostics: Diagnostics) -> None:
    """Raise or warn for the stage's composition errors (module docstring),
    and name each ``.mtlx`` document composed from its translation."""
    report_substitutions(stage, diagnostics)
    for error in stage.GetCompositionErrors():
        message = str(error).strip()
        site = _site_path(error)
        error_type = error.errorType
        if error_type == Pcp.ErrorType_MutedAssetPath:
            continue  # muting is a deliberate choice of whoever opened it
        if error_type == Pcp.ErrorType_InvalidSublayerPath:
            sublayer = _first_asset(message)
            raise InputError(
                f"cannot load sublayer: {message}", where=sublayer or stage_name(stage)
            )
        if error_type == Pcp.ErrorType_InvalidAssetPath:
            asset = _first_asset(message)
            if asset and is_substituted(stage, site, asset):
                continue  # composed from the document's translation instead
            if asset and not _exists(asset):
                raise InputError(f"asset does not exist ({message})", where=asset)
            if "Cannot determine file format" not in message:
                raise InputError(f"cannot read asset ({message})", where=asset or site)
        diagnostics.warn("composition", site, message)


def _site_path(error) -> str:
    """The prim path a Pcp error was found at (its root site's path)."""
    site = str(getattr(error, "rootSite", ""))
    match = re.search(r"<([^>]*)>\s*$", site)
    return match.group(1) if match else site


def _first_asset(message: str) -> str:
    match = _ASSET.search(message)
    if not match:
        return ""
    # Strip file-format arguments (":SDF_FORMAT_ARGS:...") from the path.
    return match.group(1).split(":SDF_FORMAT_ARGS:")[0]


def _exists(asset: str) -> bool:
    if "://" in asset or asset.startswith("anon:"):
        return True  # not a plain file: let the resolver's message stand
    return os.path.exists(asset)


def _tf_reason(error: Tf.ErrorException) -> str:
    """The useful part of a Tf error: its commentary, without C++ locations."""
    reasons = []
    for line in str(error).splitlines():
        line = line.strip()
        match = re.search(r":\s*'(.*)'\s*$", line)
        if match:
            reasons.append(match.group(1))
        elif line:
            reasons.append(line)
    # The innermost reason (the parser's) comes first; drop USD's generic
    # "Failed to open layer" when something more specific is there.
    specific = [r for r in reasons if not r.startswith("Failed to open layer")]
    return "; ".join(specific or reasons) or "unknown error"
