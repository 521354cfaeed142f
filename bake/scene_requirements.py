"""Model only what a scene requires: what a bake generated, feature by feature.

Paper chapters 3-4 and 6 (the computation graph is "automatically generated
for the features of a specific scene during preprocessing"), docs/architecture.md 3.6.
A shot without motion blur, transparency, textures or shadows must cost
nothing for them.  `scene_requirements` puts, side by side, what the *scene*
uses - judged from the scene description alone - and what the *bake*
generated for each feature, in data and in code, and lists every feature
whose data or code is present although the scene does not use it.

How each feature shows up in a bake:

* motion blur - geometry traced at several motion times (the ray tracer's
  per-time copies of moving meshes) and a camera sampled at several times;
* depth of field - visibility rays leaving from points of the lens;
* transparency - hit lists more than one layer deep, shadow-geometry
  triangles that are not statically opaque or that let light through
  (centroid opacity below 1, what the preview's translucency maps draw),
  materials whose opacity program visibility runs, and the translucent
  casters' lookup in the preview's shadow-visibility pass (its translucency
  maps, read only when some caster lets light through);
* textures - texture files the bake read (the static programs' lookups are
  cached in the deep framebuffer; light and dome textures become samplers of
  the light shaders, ``u_ltex*`` / ``u_env*``);
* shadows - a shadow-map node per light that casts shadows, the shadow
  geometry, and the shadow lookup (``ls_shadow_hook``) in light shaders;
* dome - the background node and its lights, the dome's per-sample
  visibility (ray-cast at bake time);
* background - the background's shading samples (its view directions).

There are two kinds of need.  Geometry, camera and materials are frozen -
they are inputs of the bake's content hashes - so data or code for a
*frozen* feature (motion blur, depth of field, transparency, textures) that
the scene lacks is waste, for good.  Lights are not: the preview edits, adds
and removes them without a re-bake (`input_hashes`: nothing of
``scene.lights`` is an input).  Per-light work - a shadow-map node, the dome's
visibility rays, the background node - is generated only for the lights at
hand, but the scene data a light edit may need is kept and reported under
``kept_for_light_edits``: the opaque shadow geometry (a light switched to
cast shadows, or added, draws it), the shadow lookup in each light shader
(``shadow:enable`` is a uniform like every light input: switching it is not a
recompile) and the background's view directions (a dome added in the
preview shades them).

The scene side is recorded at bake time (`bake_record`, in the bake's stats
under ``"requirements"``), so a bake opened from disk reports the same.
"""
from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import numpy as np

from lightspeed.specialize.diagnostics import LightspeedError
from lightspeed.specialize.ir import Call
from lightspeed.specialize.materialx_library import is_materialx_shader

from .deep_framebuffer import BACKGROUND
from .scene import Material, Mesh, Scene
from .shot_setup import SamplingSettings

if TYPE_CHECKING:  # the pipeline imports this module
    from .bake_pipeline import BakeContext
    from .shot_bake import ShotBake

FEATURES = ("motion_blur", "depth_of_field", "transparency", "textures", "shadows", "dome",
            "background")
RECORD_KEY = "requirements"

# Sampler names of the generated light shaders (specialize/glsl_codegen.py,
# specialize/glsl_library.py): what each declared sampler stands for.
_TEXTURE_SAMPLER = re.compile(r"u_ltex\d+|u_env\d+_\w+")  # light / dome textures
_SHADOW_HOOKS = ("ls_shadow_hook", "ls_shadow_dir_hook")
_UNIFORM_DECLARATION = re.compile(r"^[ \t]*uniform\s+(\w+)\s+(\w+)\s*;", re.M)
_FUNCTION_DEFINITION = re.compile(r"^[ \t]*\w+\s+(\w+)\s*\([^)]*\)\s*\{", re.M)
_TIME_CHANNELS = ("global:time", "global:time_bucket")


# ------------------------------------------------------------ scene side

def scene_features(scene: Scene, settings: SamplingSettings, *,
                   background_visible: bool) -> tuple[dict[str, bool], dict[str, list[str]]]:
    """What the scene uses, from its description only: the features (a bool
    per name in `FEATURES`) and, per feature, the prims or files that make it
    used.  Whether the camera sees past the geometry (``background_visible``)
    is the one thing only visibility can tell."""
    moving = [m.path for m in scene.meshes if _moves(m.points)]
    if _moves(np.asarray(scene.camera.transforms)):
        moving.append(scene.camera.path)
    camera = scene.camera
    defocus = (settings.depth_of_field and not scene.render_settings.disable_depth_of_field
               and camera.projection == "perspective" and camera.f_stop > 0
               and camera.focus_distance > 0)
    transparent, textures = [], set()
    for mesh in scene.meshes:
        material = scene.materials.get(mesh.material_path) if mesh.material_path else None
        if may_be_transparent(mesh, material):
            transparent.append(mesh.path)
        if material is not None:
            textures |= {str(i.value) for node in material.nodes.values()
                         for i in node.texture_inputs() if i.value}
    textures |= {str(light.param("texture:file")) for light in scene.lights
                 if light.type in ("rect", "dome") and light.param("texture:file")}
    casting = [light.path for light in scene.lights if light.param("shadow:enable", True)]
    details = {
        "motion_blur": moving if len(scene.motion_times) > 1 else [],
        "depth_of_field": [camera.path] if defocus else [],
        "transparency": transparent,
        "textures": sorted(textures),
        "shadows": casting,
        "shadow_maps": [light.path for light in scene.lights
                        if light.type != "dome" and light.param("shadow:enable", True)],
        "dome": [light.path for light in scene.lights if light.type == "dome"],
        "dome_shadows": [light.path for light in scene.lights
                         if light.type == "dome" and light.param("shadow:enable", True)],
        "background": [camera.path] if background_visible else [],
    }
    return {name: bool(details[name]) for name in FEATURES}, details


def _moves(samples: np.ndarray) -> bool:
    """Whether per-time samples (leading axis: motion time) differ."""
    return samples.shape[0] > 1 and bool(np.any(samples != samples[:1]))


def may_be_transparent(mesh: Mesh, material: Material | None) -> bool:
    """Whether the mesh's surface can let light through (UsdPreviewSurface:
    ``opacity`` below 1, or below a cut-out ``opacityThreshold``, or driven by
    a connection; a MaterialX network: unless its opacity folds to 1; without
    a usable material, Hydra's fallback reads ``displayOpacity``)."""
    surface = None
    if material is not None and material.surface is not None:
        surface = material.nodes.get(material.surface.node)
    if surface is not None and is_materialx_shader(surface.shader_id):
        return not _materialx_opaque(material)
    if surface is None or surface.shader_id != "UsdPreviewSurface":
        opacity = mesh.primvars.get("displayOpacity")
        return opacity is not None and bool(np.any(np.asarray(opacity.values) < 1.0))

    def value(name: str, default: float) -> float | None:  # None: driven by a connection
        shader_input = surface.inputs.get(name)
        if shader_input is None:
            return default
        if shader_input.connection is not None:
            return None
        return default if shader_input.value is None else float(shader_input.value)

    opacity, threshold = value("opacity", 1.0), value("opacityThreshold", 0.0)
    if opacity is None or threshold is None:
        return True
    return opacity < (threshold if threshold > 0 else 1.0)


_OPAQUE: dict[int, tuple[Material, bool]] = {}  # id -> (the material, held; opaque)


def _materialx_opaque(material: Material) -> bool:
    """A MaterialX material's opacity is whatever its graph computes: opaque
    when the lowered opacity program folds to 1 with the material's values
    (`materialx_frontend.statically_opaque`), asked once per material."""
    from lightspeed.specialize.diagnostics import Diagnostics
    from lightspeed.specialize.usdshade_frontend import lower_material

    known = _OPAQUE.get(id(material))
    if known is not None and known[0] is material:
        return known[1]
    programs = lower_material(material, Diagnostics())  # its warnings are the bake's to give
    if programs.path != material.path:  # fell back to the displayColor material
        opaque = False
    else:
        opaque = programs.opaque
    if len(_OPAQUE) > 256:
        _OPAQUE.clear()
    _OPAQUE[id(material)] = (material, opaque)
    return opaque


def bake_record(context: "BakeContext") -> dict[str, Any]:
    """What the bake saw and did that the `ShotBake` holds nowhere else: the
    scene's features and the work done for them (stored in the bake's stats
    under `RECORD_KEY`, so it goes to disk with the bake)."""
    hits, shading = context.hits, context.shading
    tracer = shading.tracer
    features, details = scene_features(
        context.scene, context.settings,
        background_visible=bool(np.any(hits.final_transmittance > 0)))
    per_time = [len(slices) for slices in tracer.points]
    materials = {}
    for material in context.materials:
        lookups = sum(1 for e in material.specialized.static.walk_expressions()
                      if isinstance(e, Call) and e.op == "texture")
        index = next(i for i, mp in enumerate(shading.material_list) if mp is material.programs)
        meshes = shading.mesh_material_index == index
        # Visibility runs the opacity program on its meshes that may let light through.
        materials[material.name] = {"texture_lookups": int(lookups),
                                    "evaluates_opacity": bool(np.any(~shading.mesh_opaque[meshes]))}
    return {
        "features": features,
        "details": details,
        "motion_samples": int(max(per_time + [len(context.scene.camera.transforms), 1])),
        "moving_meshes": int(sum(1 for n in per_time if n > 1)),
        "defocused_rays": _defocused_rays(context),
        "hit_layers_max": int(hits.layer.max()) + 1 if hits.count else 0,
        "textures_read": len(context.services.textures),
        "texture_bytes": int(context.services.textures.nbytes),
        "materials": materials,
    }


def _defocused_rays(context: "BakeContext") -> int:
    """Visibility rays that leave from a lens point off the pinhole (an
    orthographic camera has no pinhole and no lens: none)."""
    camera, hits = context.scene.camera, context.hits
    if camera.projection != "perspective" or hits.samples.count == 0:
        return 0
    rays = hits.rays
    transforms = np.asarray(camera.transforms, np.float64)
    bucket = np.minimum(hits.samples.time_bucket, len(transforms) - 1)
    eye = transforms[bucket, 3, :3] - context.shading.tracer.origin
    start = rays.start.astype(np.float64)
    lens = rays.origins - rays.directions.astype(np.float64) * start[:, None]
    offset = np.linalg.norm(lens - eye, axis=1)
    return int(np.count_nonzero(offset > 1e-5 * (1.0 + start)))


# ------------------------------------------------------------- bake side

def scene_requirements(bake: "ShotBake") -> dict:
    """What the bake generated for each feature next to what the scene
    uses (see the module docstring): ``features``, ``graph_nodes`` (count by
    kind), ``shader_variants``, ``materials`` (stored channels, GLSL bytes per
    variant, features whose code appears), ``data`` (per feature, what is
    stored), ``kept_for_light_edits`` and ``generated_without_need``."""
    record = bake.stats.get(RECORD_KEY)
    if not isinstance(record, dict) or "features" not in record:
        raise LightspeedError(f"bake {bake.name} of {bake.stage_path} has no record of the "
                              "scene's features (it predates it); re-bake", where=bake.stage_path)
    features = {name: bool(record["features"][name]) for name in FEATURES}
    details = record["details"]
    nodes = bake.graph.get("nodes", [])
    graph_nodes: dict[str, int] = {}
    for node in nodes:
        graph_nodes[node["kind"]] = graph_nodes.get(node["kind"], 0) + 1
    variant_types = {key: key.split("_", 1)[0] for key in bake.light_variants}

    materials, glsl = {}, {"texture_samplers": 0, "shadow_lookup": 0,
                           "light_shaders": 0}
    for block in bake.dfb.blocks:
        if block.material == BACKGROUND:
            continue
        shaders = bake.shaders.get(block.material)
        sources = shaders.glsl if shaders is not None else {}
        stored = [n for n, c in block.layout.channels.items()
                  if c.literal is None and c.alias_of is None]
        uses = set()
        baked = record["materials"].get(block.material, {})
        if baked.get("texture_lookups", 0):
            uses.add("textures")
        if baked.get("evaluates_opacity", False):
            uses.add("transparency")
        if any(name in stored for name in _TIME_CHANNELS):
            uses.add("motion_blur")
        for variant, source in sources.items():
            samplers = declared_samplers(source)
            functions = defined_functions(source)
            if variant != "ambient":
                glsl["light_shaders"] += 1
            if any(_TEXTURE_SAMPLER.fullmatch(s) for s in samplers):
                uses.add("textures")
                glsl["texture_samplers"] += 1
            if any(hook in functions for hook in _SHADOW_HOOKS):
                uses.add("shadows")
                glsl["shadow_lookup"] += 1
            if variant_types.get(variant) == "dome":
                uses.add("dome")
        materials[block.material] = {
            "channels": stored,
            "literal_channels": sorted(n for n, c in block.layout.channels.items()
                                       if c.literal is not None),
            "glsl_bytes": {v: len(s.encode()) for v, s in sources.items()},
            "uses": [f for f in FEATURES if f in uses],
        }

    geometry = bake.shadow_geometry
    opaque = np.asarray(geometry.opaque, bool)
    opacity = np.asarray(geometry.opacity, np.float32)
    background = next((b for b in bake.dfb.blocks if b.material == BACKGROUND), None)
    data = {
        "motion_samples": int(record["motion_samples"]),
        "moving_meshes": int(record["moving_meshes"]),
        "defocused_rays": int(record["defocused_rays"]),
        "hit_layers_max": int(record["hit_layers_max"]),
        "shadow_triangles": geometry.triangle_count,
        "non_opaque_triangles": int(np.count_nonzero(~opaque)),
        "translucent_triangles": int(np.count_nonzero(~opaque & (opacity < 1.0))),
        # The preview's shadow-visibility pass reads the translucency maps
        # exactly when the shadow geometry has casters letting light through.
        "translucent_shadow_lookup": bool(geometry.translucent),
        "materials_evaluating_opacity": sum(
            1 for m in record["materials"].values() if m.get("evaluates_opacity")),
        "shadow_map_nodes": graph_nodes.get("shadow_map", 0),
        "shadow_lookup_shaders": glsl["shadow_lookup"],
        "light_shaders": glsl["light_shaders"],
        "textures_read": int(record["textures_read"]),
        "texture_bytes": int(record["texture_bytes"]),
        "texture_lookups": int(sum(m.get("texture_lookups", 0)
                                   for m in record["materials"].values())),
        "texture_sampler_shaders": glsl["texture_samplers"],
        "dome_visibility_rows": int(sum(b.rows for b in bake.dfb.blocks
                                        if b.dome_visibility is not None)),
        "background_nodes": graph_nodes.get("background", 0),
        "background_samples": background.rows if background is not None else 0,
    }
    report = {"bake": bake.name, "features": features, "graph_nodes": graph_nodes,
              "shader_variants": list(bake.light_variants), "materials": materials,
              "data": data}
    report["kept_for_light_edits"] = _kept_for_light_edits(features, data)
    report["generated_without_need"] = _without_need(features, details, data, materials, nodes)
    return report


def declared_samplers(source: str) -> list[str]:
    """Names of the sampler uniforms a GLSL source declares."""
    return [name for kind, name in _UNIFORM_DECLARATION.findall(source) if "sampler" in kind]


def defined_functions(source: str) -> set[str]:
    """Names of the functions a GLSL source defines."""
    return set(_FUNCTION_DEFINITION.findall(source))


def _kept_for_light_edits(features: dict[str, bool], data: dict) -> list[str]:
    kept = []
    if not features["shadows"] and data["shadow_triangles"]:
        kept.append(f"shadow geometry, {data['shadow_triangles']} triangles: no light casts "
                    "shadows now, but a light switched to cast them, or added, in the "
                    "preview draws them into its shadow map without a re-bake")
    if not features["shadows"] and data["shadow_lookup_shaders"]:
        kept.append(f"the shadow lookup in {data['shadow_lookup_shaders']} light shaders: "
                    "off through the shadow:enable uniform (every light input is dynamic), "
                    "so switching it on is not a recompile")
    if not features["dome"] and data["background_samples"]:
        kept.append(f"the background's view directions, {data['background_samples']} shading "
                    "samples: no dome lights them now; a dome added in the preview does")
    return kept


def _without_need(features: dict[str, bool], details: dict, data: dict, materials: dict,
                  nodes: list[dict]) -> list[str]:
    """Every piece of data or code present for a feature the scene does not
    use (for light features: a piece generated for no light at hand)."""
    out = []

    def using(feature: str) -> list[str]:
        return [m for m, entry in materials.items() if feature in entry["uses"]]

    if not features["motion_blur"]:
        if data["moving_meshes"] or data["motion_samples"] > 1:
            out.append(f"motion blur: geometry traced at {data['motion_samples']} motion times "
                       f"({data['moving_meshes']} meshes) although nothing moves over the "
                       "shutter")
        if using("motion_blur"):
            out.append("motion blur: per-sample time channels in "
                       + ", ".join(using("motion_blur")))
    if not features["depth_of_field"] and data["defocused_rays"]:
        out.append(f"depth of field: {data['defocused_rays']} visibility rays leave from the "
                   "lens although the camera has no depth of field")
    if not features["transparency"]:
        if data["hit_layers_max"] > 1:
            out.append(f"transparency: hit lists {data['hit_layers_max']} layers deep in an "
                       "opaque scene")
        if data["non_opaque_triangles"] or data["translucent_triangles"]:
            out.append(f"transparency: {data['non_opaque_triangles']} shadow-geometry triangles "
                       f"marked not opaque ({data['translucent_triangles']} letting light "
                       "through) in an opaque scene")
        if data["materials_evaluating_opacity"]:
            out.append(f"transparency: visibility evaluates the opacity of "
                       f"{data['materials_evaluating_opacity']} materials in an opaque scene")
        if data["translucent_shadow_lookup"]:
            out.append("transparency: the shadow lookup reads translucency maps although "
                       "every caster is opaque")
    if not features["textures"]:
        if data["textures_read"] or data["texture_lookups"]:
            out.append(f"textures: {data['textures_read']} texture files read "
                       f"({data['texture_bytes']} bytes), {data['texture_lookups']} lookups, "
                       "although the scene names no texture")
        if data["texture_sampler_shaders"]:
            out.append(f"textures: texture samplers in {data['texture_sampler_shaders']} "
                       "shaders although the scene names no texture")
    casting = set(details["shadow_maps"])
    for node in nodes:
        if node["kind"] == "shadow_map" and node.get("light") not in casting:
            out.append(f"shadows: a shadow-map node for {node.get('light')}, which casts none")
    if data["dome_visibility_rows"] and not details["dome_shadows"]:
        out.append(f"dome: visibility ray-cast for {data['dome_visibility_rows']} shading "
                   "samples although no dome casts shadows")
    if not features["dome"]:
        if data["background_nodes"]:
            out.append("dome: a background node although no dome lights the background")
        if using("dome"):
            out.append(f"dome: dome light shaders for {', '.join(using('dome'))} without a dome")
    if not features["background"] and data["background_samples"]:
        out.append(f"background: {data['background_samples']} background shading samples "
                   "although the camera sees no background")
    return out


def format_scene_requirements(report: dict) -> str:
    """A short human-readable block of a `scene_requirements` report."""
    yes_no = ", ".join(f"{name} {'yes' if used else 'no'}"
                       for name, used in report["features"].items())
    lines = [f"Scene requirements of bake {report.get('bake', '?')}",
             f"  scene uses: {yes_no}",
             "  graph: " + ", ".join(f"{kind} {count}"
                                     for kind, count in report["graph_nodes"].items()),
             "  light variants: " + (", ".join(report["shader_variants"]) or "none")]
    for material, entry in report["materials"].items():
        sizes = ", ".join(f"{v} {b / 1024:.1f} KiB" for v, b in entry["glsl_bytes"].items())
        lines.append(f"  {material}: {len(entry['channels'])} stored channels "
                     f"({', '.join(entry['channels']) or 'none'}); GLSL {sizes or 'none'}; "
                     f"code for {', '.join(entry['uses']) or 'no feature'}")
    d = report["data"]
    lines.append(f"  data: {d['motion_samples']} motion samples ({d['moving_meshes']} moving "
                 f"meshes), {d['defocused_rays']} defocused rays, hit lists "
                 f"{d['hit_layers_max']} deep, {d['shadow_triangles']} shadow triangles "
                 f"({d['translucent_triangles']} translucent), {d['shadow_map_nodes']} shadow "
                 f"maps, {d['textures_read']} textures ({d['texture_bytes']} bytes), "
                 f"{d['dome_visibility_rows']} dome visibility rows, "
                 f"{d['background_samples']} background samples")
    for label, key in (("kept for light edits", "kept_for_light_edits"),
                       ("generated without need", "generated_without_need")):
        items = report.get(key, [])
        lines.append(f"  {label}:" + ("" if items else " none"))
        lines += [f"    - {item}" for item in items]
    return "\n".join(lines)
