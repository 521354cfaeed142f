"""Content hashes of everything a bake depends on (DESIGN.md section 3.5).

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
                       except the *values* of inputs an editable glob matches;
* ``texture:<path>``   the bytes of every file a static material input names
                       ("missing" when the file is absent);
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
"""
from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import os
import struct
from typing import Any, Iterable

import numpy as np

from .scene import Material, Scene, ShaderInput
from .shot_bake import BakeSettings

# Bump whenever the on-disk bake (bake_assets.py) or what the bake computes
# changes meaning: every older bake then reports "format" as changed.
BAKE_FORMAT_VERSION = 4  # 2: GLSL with the sample-list mode; 3: only needed shadow code;
# 4: light samples seeded by the light's path
FORMAT_TOKEN = f"lightspeed-bake/{BAKE_FORMAT_VERSION}"

HASH_CHARS = 20  # 80 bits: collisions are not a practical concern
MISSING = "missing"

_CHUNK = 1 << 20


def scene_input_hashes(scene: Scene, settings: BakeSettings,
                       editable_globs: Iterable[str] | None = None) -> dict[str, str]:
    """Input name -> content hash for every input the bake of ``scene`` with
    ``settings`` depends on.  ``editable_globs`` (default
    ``settings.editable``) name the material parameters that stay dynamic:
    their values are left out, so editing them never stales the bake."""
    globs = tuple(settings.editable if editable_globs is None else editable_globs)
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
        hashes[f"material:{path}"] = _material_hash(material, globs)
        textures.update(_texture_files(material, globs))
    for file in sorted(textures):
        hashes[f"texture:{file}"] = file_hash(file)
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


def is_dynamic(shader_input: ShaderInput, globs: Iterable[str]) -> bool:
    """Whether an editable-parameter glob matches the input's USD attribute
    (the same rule the specializer uses to keep a parameter dynamic)."""
    return bool(shader_input.param_path) and any(
        fnmatch.fnmatchcase(shader_input.param_path, g) for g in globs)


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


def material_input_hash(material: Material, globs: Iterable[str]) -> str:
    """The ``material:<path>`` hash: a material edit that leaves it equal
    changed editable values only, which the preview re-shades."""
    return _material_hash(material, tuple(globs))


def _material_hash(material: Material, globs: tuple[str, ...]) -> str:
    nodes = []
    for node_path in sorted(material.nodes):
        node = material.nodes[node_path]
        inputs = []
        for name in sorted(node.inputs):
            shader_input = node.inputs[name]
            if is_dynamic(shader_input, globs):
                # The value is a uniform of the dynamic program; only the
                # structure (that the input exists, its type, what it is
                # connected to) shapes the bake.
                inputs.append(("dynamic", shader_input.name, shader_input.type_name,
                               shader_input.connection, shader_input.param_path))
            else:
                inputs.append(("static", shader_input))
        nodes.append((node.path, node.shader_id, tuple(inputs)))
    return content_hash((material.path, material.material_id, material.surface,
                         material.displacement, tuple(nodes)))


def _texture_files(material: Material, globs: tuple[str, ...]) -> set[str]:
    """Absolute paths of the files static asset inputs name."""
    files = set()
    for node in material.nodes.values():
        for shader_input in node.inputs.values():
            if (shader_input.type_name == "asset" and isinstance(shader_input.value, str)
                    and shader_input.value and not is_dynamic(shader_input, globs)):
                files.add(os.path.abspath(shader_input.value))
    return files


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
