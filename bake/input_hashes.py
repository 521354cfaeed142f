"""Content hashes of everything a bake depends on (docs/architecture.md section 3.5).

A bake is valid for exactly the inputs it was made from: the geometry, the
camera, the static half of every material it shades, the texture files those
materials read, the render settings and the bake's own settings and format.
Each gets one content hash under a readable name, so a stale bake is
detected - and the user is told *which* input changed - instead of being
silently reused:

* ``mesh:<path>``      every field of the synced mesh (points at all motion
                       times, topology, normals, primvars, binding, prim id);
* ``camera:<path>``    every field of the synced camera;
* ``material:<path>``  every node and input of a material the meshes bind,
                       except the *values* of inputs an editable glob matches
                       (an input that reaches opacity is never editable, so
                       its value always counts: `visibility_parameters`);
* ``texture:<file>``   the bytes of every file a static material input names
                       ("missing" when the file is absent, "not-an-image"
                       when it does not open as an image: nothing but a
                       texture is ever read into a layer others may share);
* ``render:settings``  the stage's render settings, the frame, the motion
                       times and the `BakeSettings`;
* ``format``           the bake-format version (a format change invalidates
                       old bakes).

What is *not* an input matters as much (paper chapter 1: the preview exists
so that lights can change without re-baking): nothing of ``scene.lights`` -
parameters, transforms, light textures, link masks - enters any hash, and
neither does the value of an editable material parameter.  Their edits are
what the preview re-shades.

Hashes are SHA-256 over a canonical, type-tagged byte stream (arrays by
dtype, shape and bytes; dictionaries in sorted key order), never Python's
per-process ``hash``, so they agree across processes and machines.

Files are named relative to the stage's folder (`asset_key`), in the keys and
inside the material hashes, so a shot moved or copied with its textures and
bake stays fresh; a texture outside the stage's folder tree keeps its
absolute path, and is reported (moving the shot without it changes the bake).
"""
from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import os
import struct
from typing import Any, Iterable

import numpy as np

from lightspeed.specialize.diagnostics import Diagnostics, InputError
from lightspeed.specialize.specializer import visibility_parameters
from lightspeed.specialize.textures import probe_texture
from lightspeed.specialize.usdshade_frontend import lower_material

from .scene import Material, Scene, ShaderInput
from .shot_bake import BakeSettings

# Bump whenever the on-disk bake (bake_assets.py) or what the bake computes
# changes meaning: every older bake then reports "format" as changed.
BAKE_FORMAT_VERSION = 5  # 2: GLSL with the sample-list mode; 3: only needed shadow code;
# 4: light samples seeded by the light's path; 5: light shaders read each sample's shadow
# visibility (the lookup is a pass of the preview's own)
FORMAT_TOKEN = f"lightspeed-bake/{BAKE_FORMAT_VERSION}"

HASH_CHARS = 20  # 80 bits: collisions are not a practical concern
MISSING = "missing"
NOT_AN_IMAGE = "not-an-image"

_CHUNK = 1 << 20


def scene_input_hashes(scene: Scene, settings: BakeSettings,
                       editable_globs: Iterable[str] | None = None,
                       diagnostics: Diagnostics | None = None) -> dict[str, str]:
    """Input name -> content hash for every input the bake of ``scene`` with
    ``settings`` depends on.  ``editable_globs`` (default
    ``settings.editable``) name the material parameters that stay dynamic:
    their values are left out, so editing them never stales the bake.
    ``diagnostics`` hears of textures outside the stage's folder or that are
    not images."""
    globs = tuple(settings.editable if editable_globs is None else editable_globs)
    root = stage_folder(scene.stage_path)
    hashes: dict[str, str] = {}
    for mesh in scene.meshes:
        hashes[f"mesh:{mesh.path}"] = content_hash(mesh)
    hashes[f"camera:{scene.camera.path}"] = content_hash(scene.camera)
    used = sorted({m.material_path for m in scene.meshes if m.material_path})
    textures: set[str] = set()
    for path in used:
        material = scene.materials.get(path)
        if material is None:
            # The binding names a material the sync did not produce (the
            # renderer falls back); authoring it later must stale the bake.
            hashes[f"material:{path}"] = MISSING
            continue
        frozen = visibility_paths(material) if globs else frozenset()
        hashes[f"material:{path}"] = _material_hash(material, globs, root, frozen)
        textures.update(_texture_files(material, globs, frozen))
    for file in sorted(textures):
        key = asset_key(file, root)
        if os.path.isabs(key) and diagnostics is not None:
            diagnostics.warn("asset-outside-stage", file,
                             f"the texture is outside the stage's folder {root}: a moved or "
                             "copied shot without it sees its bake as changed")
        hashes[f"texture:{key}"] = texture_hash(file, diagnostics)
    hashes["render:settings"] = content_hash({
        "render_settings": scene.render_settings,
        "frame": float(scene.frame),
        "motion_times": tuple(float(t) for t in scene.motion_times),
        "meters_per_unit": float(scene.meters_per_unit),
        "up_axis": scene.up_axis,
        "time_codes_per_second": float(scene.time_codes_per_second),
        "bake": settings.as_dict(),
    })
    hashes["format"] = FORMAT_TOKEN
    return hashes


def is_dynamic(shader_input: ShaderInput, globs: Iterable[str],
               frozen: frozenset[str] = frozenset()) -> bool:
    """Whether an editable-parameter glob matches the input's USD attribute
    and it is not ``frozen`` (reaching visibility) - the rule the specializer
    uses to keep a parameter dynamic."""
    return bool(shader_input.param_path) and shader_input.param_path not in frozen and any(
        fnmatch.fnmatchcase(shader_input.param_path, g) for g in globs)


def visibility_paths(material: Material) -> frozenset[str]:
    """The USD attributes of ``material`` that its opacity depends on
    (`specializer.visibility_parameters` of its lowered surface program):
    never editable, so always part of its hash."""
    program = lower_material(material, Diagnostics()).surface
    return frozenset(program.params[name].path for name in visibility_parameters(program)
                     if program.params[name].path)


def stage_folder(stage_path: str) -> str:
    """The folder the stage's files are named relative to."""
    return os.path.dirname(os.path.abspath(stage_path)) if stage_path else os.getcwd()


def asset_key(file: str, root: str) -> str:
    """``file`` relative to the stage folder ``root`` (POSIX separators), or
    absolute when it lies outside that folder's tree."""
    file = os.path.abspath(file)
    try:
        inside = os.path.commonpath([file, root]) == root
    except ValueError:  # another drive
        inside = False
    return os.path.relpath(file, root).replace(os.sep, "/") if inside else file


def texture_hash(path: str, diagnostics: Diagnostics | None = None) -> str:
    """`file_hash` of a file the texture loader accepts (`probe_texture`:
    the header, and PNG's checksums, say it is the image it claims to be);
    anything else is named, not read: a stage naming ``/etc/shadow`` as a
    texture gets "not-an-image"."""
    if not os.path.isfile(path):
        return MISSING
    try:
        probe_texture(path)
    except InputError as exc:
        if diagnostics is not None:
            diagnostics.warn("not-an-image", path, f"a texture input names a file that is not "
                             f"a usable image ({exc.message}); it is not read into the bake's "
                             "hashes (the renderer uses the texture's fallback)")
        return NOT_AN_IMAGE
    return file_hash(path)


def content_hash(value: Any) -> str:
    """SHA-256 (shortened) of ``value``'s canonical encoding."""
    digest = hashlib.sha256()
    _feed(digest, value)
    return digest.hexdigest()[:HASH_CHARS]


def file_hash(path: str) -> str:
    """SHA-256 (shortened) of a file's bytes, or "missing"."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(_CHUNK), b""):
                digest.update(chunk)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        return MISSING
    return digest.hexdigest()[:HASH_CHARS]


def material_input_hash(material: Material, globs: Iterable[str], stage_path: str) -> str:
    """The ``material:<path>`` hash: a material edit that leaves it equal
    changed editable values only, which the preview re-shades."""
    globs = tuple(globs)
    return _material_hash(material, globs, stage_folder(stage_path),
                          visibility_paths(material) if globs else frozenset())


def _material_hash(material: Material, globs: tuple[str, ...], root: str,
                   frozen: frozenset[str]) -> str:
    nodes = []
    for node_path in sorted(material.nodes):
        node = material.nodes[node_path]
        inputs = []
        for name in sorted(node.inputs):
            shader_input = node.inputs[name]
            if is_dynamic(shader_input, globs, frozen):
                # The value is a uniform of the dynamic program; only the
                # structure (that the input exists, its type, what it is
                # connected to) shapes the bake.
                inputs.append(("dynamic", shader_input.name, shader_input.type_name,
                               shader_input.connection, shader_input.param_path))
            elif _is_file(shader_input):
                # The file by its name relative to the stage; its bytes
                # are the texture's own hash.
                inputs.append(("static", dataclasses.replace(
                    shader_input, value=asset_key(shader_input.value, root))))
            else:
                inputs.append(("static", shader_input))
        nodes.append((node.path, node.shader_id, tuple(inputs)))
    key = (material.path, material.material_id, material.surface, material.displacement,
           tuple(nodes))
    if material.is_materialx:
        # MaterialX nodes mean what the installed library's definitions say.
        from lightspeed.specialize.materialx_library import library_version

        key += (material.fallback_surface, "materialx", library_version())
    return content_hash(key)


def _is_file(shader_input: ShaderInput) -> bool:
    return (shader_input.type_name == "asset" and isinstance(shader_input.value, str)
            and bool(shader_input.value))


def _texture_files(material: Material, globs: tuple[str, ...],
                   frozen: frozenset[str]) -> set[str]:
    """Absolute paths of the files static asset inputs name."""
    return {os.path.abspath(shader_input.value) for node in material.nodes.values()
            for shader_input in node.inputs.values()
            if _is_file(shader_input) and not is_dynamic(shader_input, globs, frozen)}


def _feed(digest, value: Any) -> None:
    """Type-tagged, length-prefixed encoding: distinct values never share a
    byte stream (1 vs 1.0 vs True, ("ab",) vs ("a", "b"))."""
    if value is None:
        digest.update(b"N")
    elif isinstance(value, (bool, np.bool_)):
        digest.update(b"T" if value else b"F")
    elif isinstance(value, (int, np.integer)):
        text = str(int(value)).encode()
        digest.update(b"I" + struct.pack("<Q", len(text)) + text)
    elif isinstance(value, (float, np.floating)):
        digest.update(b"D" + struct.pack("<d", float(value)))
    elif isinstance(value, str):
        data = value.encode("utf-8", "surrogatepass")
        digest.update(b"S" + struct.pack("<Q", len(data)) + data)
    elif isinstance(value, bytes):
        digest.update(b"B" + struct.pack("<Q", len(value)) + value)
    elif isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        if array.dtype == object:
            raise TypeError("object arrays have no canonical content hash")
        header = f"{array.dtype.str}{array.shape}".encode()
        digest.update(b"A" + struct.pack("<QQ", len(header), array.nbytes) + header)
        digest.update(array.data)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = dataclasses.fields(value)
        name = type(value).__qualname__.encode()
        digest.update(b"C" + struct.pack("<QQ", len(name), len(fields)) + name)
        for f in fields:
            _feed(digest, f.name)
            _feed(digest, getattr(value, f.name))
    elif isinstance(value, dict):
        digest.update(b"M" + struct.pack("<Q", len(value)))
        for key in sorted(value, key=lambda k: (type(k).__name__, str(k))):
            _feed(digest, key)
            _feed(digest, value[key])
    elif isinstance(value, (tuple, list)):
        digest.update(b"L" + struct.pack("<Q", len(value)))
        for item in value:
            _feed(digest, item)
    elif isinstance(value, (set, frozenset)):
        _feed(digest, sorted(value, key=lambda k: (type(k).__name__, str(k))))
    else:
        raise TypeError(f"no canonical content hash for {type(value).__name__}")
