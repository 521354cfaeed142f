"""The UsdShade shader ids Lightspeed can lower to its shading IR.

docs/architecture.md section 3.2: each node's implementation is written once, in the IR
(`specialize/usdshade_nodes.py`, and `specialize/materialx_nodes.py` for MaterialX).  The scene sync consults this list to report
unsupported shader prims by path without knowing how the nodes are built.
"""
from __future__ import annotations

from .materialx_library import is_materialx_shader

PRIMVAR_READER_IDS = frozenset(
    f"UsdPrimvarReader_{t}"
    for t in ("float", "float2", "float3", "float4", "int", "normal", "point", "vector")
)

SUPPORTED_SHADER_IDS = frozenset(
    {"UsdPreviewSurface", "UsdUVTexture", "UsdTransform2d"} | PRIMVAR_READER_IDS
)


def is_supported_shader(shader_id: str) -> bool:
    """A UsdShade id we lower: the UsdPreviewSurface family, or a MaterialX
    node definition (``ND_*``) that the MaterialX front-end can lower."""
    if shader_id in SUPPORTED_SHADER_IDS:
        return True
    if is_materialx_shader(shader_id):
        from .materialx_frontend import definition_support

        return definition_support(shader_id) is None
    return False
