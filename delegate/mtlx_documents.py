"""MaterialX documents referenced from USD layers, composed without usdMtlx.

A USD layer may reference (or payload) a ``.mtlx`` document the way it
references another layer: ``references = @./look.mtlx@</MaterialX/Materials>``.
A full USD build reads the document through the usdMtlx file-format plugin,
which presents it as UsdShade prims: every material at
``/MaterialX/Materials/<name>``, its shaders and node graphs beneath it, each
shader's ``info:id`` the MaterialX node definition (``ND_standard_surface_
surfaceshader``).  usd-core from PyPI has no such plugin, so the arc fails
("Cannot determine file format") and the materials are silently absent.

This module puts them back (docs/architecture.md section 3.2, front-end 2:
the MaterialX front-end reads UsdShade prims, whatever wrote them):

* **Translation** (`translate_document`): the document is read with the
  MaterialX API against the standard data libraries
  (`specialize.materialx_library.library`) and written as UsdShade specs into
  an anonymous in-memory layer with usdMtlx's layout.  Each material holds
  every shader and node graph it reads, so a reference to one material is
  self-contained.  Values keep their MaterialX types (MaterialX specification,
  "MaterialX Data Types"), file names become asset paths anchored at the
  document's folder (with any ``fileprefix``), the active ``colorspace`` of a
  colour or file value becomes the attribute's ``colorSpace``, and
  connections (``nodename``, ``nodegraph``/``output``, ``interfacename``)
  become UsdShade connections.
* **Substitution** (`substitute_mtlx_documents`): every arc whose ``.mtlx``
  asset failed to compose is re-authored on the stage's session layer as an
  explicit list of the prim's references (or payloads) in which the document
  is replaced by its translation, the arc's other items kept in order.  The
  stage recomposes as a full USD build would compose it; the layers on disk
  are never touched.  The translations are held for as long as the stage's
  session layer lives (`substitutions`).

An arc authored in a layer outside the stage's root layer stack (inside a
referenced asset, or in a variant) cannot be removed from the session layer;
its translation is added to the prim's root arcs instead (weakest), and the
failed arc's composition error is then not reported (`is_substituted`).
"""

from __future__ import annotations

import os
import re
import threading
from dataclasses import dataclass, field
from typing import Any, Iterable

from pxr import Gf, Pcp, Sdf, Tf, Usd, Vt

from lightspeed.specialize.diagnostics import Diagnostics, InputError

# Where usdMtlx puts a document's materials.
MATERIALX_ROOT = Sdf.Path("/MaterialX")
MATERIALS_PATH = MATERIALX_ROOT.AppendChild("Materials")
WARNING = "materialx-document"

_ARCS = ("references", "payloads")
_LIST_FIELDS = ("explicitItems", "prependedItems", "appendedItems", "deletedItems",
                "addedItems", "orderedItems")
_ASSET = re.compile(r"@([^@]+)@")

# MaterialX material inputs -> UsdShade material terminals (``outputs:mtlx:*``).
_TERMINALS = {"surfaceshader": "surface", "displacementshader": "displacement",
              "volumeshader": "volume"}
# MaterialX types -> Sdf value types; shader and closure types are tokens,
# as usdMtlx writes them (a connection carries no value).
SDF_VALUE_TYPES = {
    "float": Sdf.ValueTypeNames.Float,
    "integer": Sdf.ValueTypeNames.Int,
    "boolean": Sdf.ValueTypeNames.Bool,
    "color3": Sdf.ValueTypeNames.Color3f,
    "color4": Sdf.ValueTypeNames.Color4f,
    "vector2": Sdf.ValueTypeNames.Float2,
    "vector3": Sdf.ValueTypeNames.Float3,
    "vector4": Sdf.ValueTypeNames.Float4,
    "matrix33": Sdf.ValueTypeNames.Matrix3d,
    "matrix44": Sdf.ValueTypeNames.Matrix4d,
    "string": Sdf.ValueTypeNames.String,
    "filename": Sdf.ValueTypeNames.Asset,
    "geomname": Sdf.ValueTypeNames.String,
    "integerarray": Sdf.ValueTypeNames.IntArray,
    "floatarray": Sdf.ValueTypeNames.FloatArray,
    "booleanarray": Sdf.ValueTypeNames.BoolArray,
    "color3array": Sdf.ValueTypeNames.Color3fArray,
    "color4array": Sdf.ValueTypeNames.Color4fArray,
    "vector2array": Sdf.ValueTypeNames.Float2Array,
    "vector3array": Sdf.ValueTypeNames.Float3Array,
    "vector4array": Sdf.ValueTypeNames.Float4Array,
    "stringarray": Sdf.ValueTypeNames.StringArray,
    "geomnamearray": Sdf.ValueTypeNames.StringArray,
}
# Types whose values a colour space applies to (MaterialX specification,
# "Color Spaces and Color Management Systems": colour values and images).
_COLOR_VALUE_TYPES = frozenset({"color3", "color4", "color3array", "color4array", "filename"})
_VECTOR_ARRAYS = {"color3array": (3, Gf.Vec3f, Vt.Vec3fArray),
                  "color4array": (4, Gf.Vec4f, Vt.Vec4fArray),
                  "vector2array": (2, Gf.Vec2f, Vt.Vec2fArray),
                  "vector3array": (3, Gf.Vec3f, Vt.Vec3fArray),
                  "vector4array": (4, Gf.Vec4f, Vt.Vec4fArray)}


@dataclass(frozen=True)
class Substitution:
    """One failed ``.mtlx`` arc replaced by the document's translation."""

    prim_path: str   # the composed prim whose arc was replaced
    arc: str         # "references" or "payloads"
    document: str    # the .mtlx file
    layer: str       # identifier of the in-memory layer that replaced it

    @property
    def message(self) -> str:
        """The ``materialx-document`` warning naming it (at `prim_path`)."""
        return (f"{self.arc[:-1]} to {self.document} composed from its translation into "
                "UsdShade prims (this USD build has no MaterialX file-format plugin)")

    def __str__(self) -> str:
        return f"{self.prim_path}: {self.message}"


@dataclass
class _StageRecord:
    """What one stage's substitutions hold alive: the translated layers."""

    layers: dict[str, Sdf.Layer] = field(default_factory=dict)      # document -> layer
    substitutions: list[Substitution] = field(default_factory=list)


# Keyed by the stage's session layer identifier: a stage's session layer lives
# exactly as long as the stage, and records of expired ones are dropped.
_RECORDS: dict[str, _StageRecord] = {}
_RECORDS_LOCK = threading.Lock()


# ---------------------------------------------------------------- translation

def read_document(path: str) -> Any:
    """The MaterialX document at ``path`` with the standard libraries as its
    data library; `InputError` naming the file when it is missing or does not
    parse."""
    import MaterialX as mx

    from lightspeed.specialize.materialx_library import library

    if not os.path.isfile(path):
        raise InputError("MaterialX document does not exist", where=path)
    document = mx.createDocument()
    try:
        mx.readFromXmlFile(document, path)
    except Exception as error:  # ExceptionParseError, ExceptionFileMissing, ...
        reason = str(error).replace(path, "").strip(" :") or type(error).__name__
        raise InputError(f"cannot read MaterialX document ({reason})", where=path) from None
    # Nodes find their definitions in the libraries without copying them in.
    document.setDataLibrary(library())
    return document


def translate_document(path: str, diagnostics: Diagnostics | None = None) -> Sdf.Layer:
    """The document at ``path`` as UsdShade specs in a new anonymous layer
    (usdMtlx's ``/MaterialX/Materials/<name>`` layout, default prim
    ``MaterialX``).  Validation problems and nodes without a standard
    definition are warnings naming the file."""
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    path = os.path.abspath(path)
    document = read_document(path)
    valid, message = document.validate()
    if not valid:
        problems = [line.strip() for line in message.splitlines() if line.strip()]
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        diagnostics.warn(WARNING, path, f"MaterialX validation: {problems[0]}{more}")
    return _Translator(document, path, diagnostics).translate()


class _Translator:
    """Writes one document's materials as UsdShade specs.

    Each material's network is written beneath it; within a material a node
    or node graph read twice is written once (keyed by its prim path).
    """

    def __init__(self, document: Any, path: str, diagnostics: Diagnostics):
        self.document = document
        self.path = path
        self.folder = os.path.dirname(path)
        self.diagnostics = diagnostics
        # The tag ends in .usda: Sdf picks an anonymous layer's format from it.
        self.layer = Sdf.Layer.CreateAnonymous(f"{path}.usda")

    def translate(self) -> Sdf.Layer:
        with Sdf.ChangeBlock():
            root = Sdf.PrimSpec(self.layer, MATERIALX_ROOT.name, Sdf.SpecifierDef)
            materials = Sdf.PrimSpec(root, MATERIALS_PATH.name, Sdf.SpecifierDef)
            self.layer.defaultPrim = MATERIALX_ROOT.name
            for material in self.document.getMaterialNodes():
                self._material(material, materials)
        return self.layer

    # -- prims

    def _material(self, material: Any, parent: Sdf.PrimSpec) -> None:
        spec = Sdf.PrimSpec(parent, _prim_name(material.getName()), Sdf.SpecifierDef, "Material")
        for port in material.getInputs():
            terminal = _TERMINALS.get(port.getType())
            if terminal is None:
                self._warn(f"material {material.getName()}: input {port.getName()} "
                           f"({port.getType()}) has no UsdShade terminal; not translated")
                continue
            source = self._source(port, self.document, spec.path, spec.path)
            attr = Sdf.AttributeSpec(spec, f"outputs:mtlx:{terminal}", Sdf.ValueTypeNames.Token)
            if source is not None:
                attr.connectionPathList.explicitItems = [source]

    def _node(self, node: Any, parent_path: Sdf.Path, material_path: Sdf.Path) -> Sdf.Path:
        path = parent_path.AppendChild(_prim_name(node.getName()))
        if self.layer.GetPrimAtPath(path):
            return path  # read twice in this material: written once
        spec = Sdf.PrimSpec(self.layer.GetPrimAtPath(parent_path), path.name,
                            Sdf.SpecifierDef, "Shader")
        nodedef = node.getNodeDef()
        if nodedef is None:
            self._warn(f"node {node.getNamePath()} ({node.getCategory()}, {node.getType()}) "
                       "has no definition in the document or the standard libraries; "
                       "translated without an info:id")
            outputs = [(out.getName(), out.getType()) for out in node.getOutputs()] \
                or [("out", node.getType())]
        else:
            if self._library_definition(nodedef.getName()) is None:
                self._warn(f"node {node.getNamePath()} uses {nodedef.getName()}, a definition "
                           "of the document that the standard libraries lack")
            info_id = Sdf.AttributeSpec(spec, "info:id", Sdf.ValueTypeNames.Token,
                                        Sdf.VariabilityUniform)
            info_id.default = nodedef.getName()
            outputs = [(out.getName(), out.getType()) for out in nodedef.getActiveOutputs()]
        for name, mx_type in outputs:
            self._output(spec, name, mx_type)
        scope = node.getParent()
        for port in node.getInputs():
            declared = nodedef.getActiveInput(port.getName()) if nodedef is not None else None
            self._input(spec, port, declared, scope, parent_path, material_path)
        return path

    def _graph(self, graph: Any, material_path: Sdf.Path) -> Sdf.Path:
        path = material_path.AppendChild(_prim_name(graph.getName()))
        if self.layer.GetPrimAtPath(path):
            return path
        spec = Sdf.PrimSpec(self.layer.GetPrimAtPath(material_path), path.name,
                            Sdf.SpecifierDef, "NodeGraph")
        # Interface inputs read from the graph's parent scope (the document).
        for port in graph.getInputs():
            self._input(spec, port, None, graph.getParent(), material_path, material_path)
        for node in graph.getNodes():
            self._node(node, path, material_path)
        for port in graph.getOutputs():
            attr = self._output(spec, port.getName(), port.getType())
            source = self._source(port, graph, path, material_path)
            if source is not None:
                attr.connectionPathList.explicitItems = [source]
        return path

    # -- properties

    def _output(self, spec: Sdf.PrimSpec, name: str, mx_type: str) -> Sdf.AttributeSpec:
        attr_name = f"outputs:{name}"
        attr = spec.attributes.get(attr_name)
        if attr is None:
            attr = Sdf.AttributeSpec(spec, attr_name, _sdf_type(mx_type))
        return attr

    def _input(self, spec: Sdf.PrimSpec, port: Any, declared: Any, scope: Any,
               scope_path: Sdf.Path, material_path: Sdf.Path) -> None:
        """One authored input: its connection, else its value."""
        mx_type = port.getType() or (declared.getType() if declared is not None else "")
        source = self._source(port, scope, scope_path, material_path)
        uniform = declared.getIsUniform() if declared is not None else port.getIsUniform()
        variability = Sdf.VariabilityUniform if uniform and source is None \
            else Sdf.VariabilityVarying
        attr = Sdf.AttributeSpec(spec, f"inputs:{port.getName()}", _sdf_type(mx_type),
                                 variability)
        if source is not None:
            attr.connectionPathList.explicitItems = [source]
            return
        if not port.getValueString():
            return
        value = self._value(port, mx_type)
        if value is None:
            self._warn(f"input {port.getNamePath()}: cannot read {mx_type} value "
                       f"{port.getValueString()!r}; left unset")
            return
        attr.default = value
        if mx_type in _COLOR_VALUE_TYPES and port.getActiveColorSpace():
            attr.SetInfo("colorSpace", port.getActiveColorSpace())

    def _source(self, port: Any, scope: Any, scope_path: Sdf.Path,
                material_path: Sdf.Path) -> Sdf.Path | None:
        """The UsdShade attribute ``port`` reads (an output of a node or node
        graph, or an interface input of the enclosing graph), writing its
        producer into the material; None for an unconnected port."""
        import MaterialX as mx

        interface = port.getInterfaceName()
        if interface:
            if scope.isA(mx.NodeGraph):
                return scope_path.AppendProperty(f"inputs:{interface}")
            self._warn(f"{port.getNamePath()}: interfacename {interface!r} outside a node graph")
            return None
        graph_name = port.getNodeGraphString()
        if graph_name:
            graph = self.document.getNodeGraph(graph_name)
            if graph is None:
                self._warn(f"{port.getNamePath()}: no node graph {graph_name!r}")
                return None
            graph_path = self._graph(graph, material_path)
            output = port.getOutputString()
            if not output:
                outputs = graph.getOutputs()
                output = outputs[0].getName() if outputs else "out"
            return graph_path.AppendProperty(f"outputs:{output}")
        node_name = port.getNodeName()
        if node_name:
            node = scope.getNode(node_name)
            if node is None:
                self._warn(f"{port.getNamePath()}: no node {node_name!r}")
                return None
            node_path = self._node(node, scope_path, material_path)
            output = port.getOutputString() or _default_output(node)
            self._output(self.layer.GetPrimAtPath(node_path), output,
                         port.getType() or node.getType())
            return node_path.AppendProperty(f"outputs:{output}")
        output_name = port.getOutputString()
        if output_name and port.isA(mx.Input):
            # An output element of the enclosing scope (the document's own
            # outputs), which names the producer.
            output = scope.getOutput(output_name)
            if output is not None:
                return self._source(output, scope, scope_path, material_path)
            self._warn(f"{port.getNamePath()}: no output {output_name!r}")
        return None

    def _value(self, port: Any, mx_type: str) -> Any:
        if mx_type == "filename":
            return Sdf.AssetPath(self._file(port.getResolvedValueString()))
        if mx_type in ("string", "geomname"):
            return port.getValueString()
        if mx_type in _VECTOR_ARRAYS:
            return _vector_array(mx_type, port.getValueString())
        value = port.getValue()
        return None if value is None else _usd_value(mx_type, value)

    def _file(self, name: str) -> str:
        """A file name as an absolute asset path: the anonymous layer has no
        folder of its own to anchor relative names at (MaterialX resolves them
        against the document, after ``fileprefix``)."""
        if not name or "://" in name or os.path.isabs(name):
            return name
        return os.path.normpath(os.path.join(self.folder, name))

    def _library_definition(self, name: str) -> Any:
        from lightspeed.specialize.materialx_library import library

        return library().getNodeDef(name)

    def _warn(self, message: str) -> None:
        self.diagnostics.warn(WARNING, self.path, message)


def _prim_name(name: str) -> str:
    # MaterialX names may carry a namespace prefix ("ns:name").
    return Tf.MakeValidIdentifier(name.replace(":", "_"))


def _sdf_type(mx_type: str) -> Sdf.ValueTypeName:
    return SDF_VALUE_TYPES.get(mx_type, Sdf.ValueTypeNames.Token)


def _default_output(node: Any) -> str:
    nodedef = node.getNodeDef()
    outputs = nodedef.getActiveOutputs() if nodedef is not None else []
    return outputs[0].getName() if outputs else "out"


def _usd_value(mx_type: str, value: Any) -> Any:
    """A MaterialX value (from ``getValue``) as the Sdf type's value."""
    if mx_type == "float":
        return float(value)
    if mx_type == "integer":
        return int(value)
    if mx_type == "boolean":
        return bool(value)
    if mx_type in ("color3", "vector3"):
        return Gf.Vec3f(*value.asTuple())
    if mx_type in ("color4", "vector4"):
        return Gf.Vec4f(*value.asTuple())
    if mx_type == "vector2":
        return Gf.Vec2f(*value.asTuple())
    if mx_type in ("matrix33", "matrix44"):
        # Both are row-major with row vectors (MaterialX specification,
        # "Matrix Types"), as Gf matrices are: copied element for element.
        n = value.numRows()
        rows = [[value[i, j] for j in range(n)] for i in range(n)]
        return Gf.Matrix3d(rows) if n == 3 else Gf.Matrix4d(rows)
    if mx_type == "integerarray":
        return Vt.IntArray([int(v) for v in value])
    if mx_type == "floatarray":
        return Vt.FloatArray([float(v) for v in value])
    if mx_type == "booleanarray":
        return Vt.BoolArray([bool(v) for v in value])
    if mx_type in ("stringarray", "geomnamearray"):
        return Vt.StringArray([str(v) for v in value])
    return None


def _vector_array(mx_type: str, text: str) -> Any:
    """A vector or colour array from its comma-separated string (the
    MaterialX Python API returns these unparsed)."""
    size, element, array = _VECTOR_ARRAYS[mx_type]
    try:
        numbers = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        return None
    if len(numbers) % size:
        return None
    return array([element(*numbers[i:i + size]) for i in range(0, len(numbers), size)])


# ---------------------------------------------------------------- substitution

def substitute_mtlx_documents(stage: Usd.Stage,
                              diagnostics: Diagnostics | None = None) -> list[Substitution]:
    """Replace each ``.mtlx`` arc that failed to compose on ``stage`` by the
    document's translation, through the session layer (module docstring).

    Returns the substitutions made by this call; each is also a
    ``materialx-document`` warning naming the prim and the document, so
    ``lightspeed info`` lists it.  A missing or unreadable document is an
    `InputError` naming the file.  Arcs on instance proxies are left as they
    are (their composition error stays).
    """
    diagnostics = diagnostics if diagnostics is not None else Diagnostics()
    failed = _failed_mtlx_arcs(stage)
    if not failed:
        return []
    record = _record(stage)
    made: list[Substitution] = []
    with Sdf.ChangeBlock():
        for prim_path, documents in failed.items():
            prim = stage.GetPrimAtPath(prim_path)
            if not prim or prim.IsInstanceProxy() or prim.IsInPrototype():
                continue  # the session layer cannot edit inside an instance
            for arc in _ARCS:
                made.extend(_substitute_arc(stage, prim, arc, documents, record, diagnostics))
    with _RECORDS_LOCK:
        record.substitutions.extend(made)
    report_substitutions(stage, diagnostics)
    return made


def report_substitutions(stage: Usd.Stage, diagnostics: Diagnostics) -> None:
    """Warn (``materialx-document``, at the prim) for every substitution made
    on ``stage``: whoever checks the stage's composition hears of them."""
    for substitution in substitutions(stage):
        diagnostics.warn(WARNING, substitution.prim_path, substitution.message)


def substitutions(stage: Usd.Stage) -> list[Substitution]:
    """Every substitution made on ``stage`` so far."""
    with _RECORDS_LOCK:
        record = _RECORDS.get(stage.GetSessionLayer().identifier)
        return list(record.substitutions) if record else []


def is_substituted(stage: Usd.Stage, prim_path: str, asset: str) -> bool:
    """True when the failed arc to ``asset`` at ``prim_path`` was replaced by
    a translation (its composition error is then no longer a problem)."""
    asset = _normalized(asset)
    return any(s.prim_path == prim_path and s.document == asset for s in substitutions(stage))


def _record(stage: Usd.Stage) -> _StageRecord:
    with _RECORDS_LOCK:
        for identifier in [k for k in _RECORDS if Sdf.Layer.Find(k) is None]:
            del _RECORDS[identifier]  # that stage is gone: release its translations
        return _RECORDS.setdefault(stage.GetSessionLayer().identifier, _StageRecord())


def _failed_mtlx_arcs(stage: Usd.Stage) -> dict[str, set[str]]:
    """Composed prim path -> the ``.mtlx`` documents whose arcs failed there.

    The composition errors are where usd-core reports them, so a stage
    without ``.mtlx`` arcs costs nothing more to open."""
    failed: dict[str, set[str]] = {}
    for error in stage.GetCompositionErrors():
        if error.errorType != Pcp.ErrorType_InvalidAssetPath:
            continue
        asset = first_asset(str(error))
        if asset and is_mtlx(asset):
            failed.setdefault(error_site(error), set()).add(_normalized(asset))
    return failed


def _substitute_arc(stage: Usd.Stage, prim: Usd.Prim, arc: str, documents: set[str],
                    record: _StageRecord, diagnostics: Diagnostics) -> list[Substitution]:
    """Author ``prim``'s ``arc`` on the session layer with its failed
    documents replaced; the substitutions made."""
    path = prim.GetPath()
    items = _root_stack_items(stage, path, arc)
    # Failed arcs authored below the root layer stack (in a referenced layer
    # or a variant): added after the root stack's own, the weakest place.
    local = {(layer.identifier, path) for layer in stage.GetLayerStack(includeSessionLayers=True)}
    nested = []
    for spec in prim.GetPrimStack():
        if (spec.layer.identifier, spec.path) in local:
            continue
        for item in _spec_items(spec, arc):
            anchored = _anchored(item, spec.layer, Sdf.LayerOffset())
            if _document_of(anchored) in documents and anchored not in nested:
                nested.append(anchored)
    if not any(_document_of(item) in documents for item in items + nested):
        return []
    made = []
    replaced = []
    for item in items + nested:
        document = _document_of(item)
        if document not in documents:
            replaced.append(item)
            continue
        layer = record.layers.get(document)
        if layer is None:
            layer = record.layers[document] = translate_document(document, diagnostics)
        replaced.append(_retargeted(item, layer.identifier))
        substitution = Substitution(str(path), arc, document, layer.identifier)
        if substitution not in made:
            made.append(substitution)
    spec = Sdf.CreatePrimInLayer(stage.GetSessionLayer(), path)
    list_op = spec.referenceList if arc == "references" else spec.payloadList
    list_op.ClearEditsAndMakeExplicit()
    list_op.explicitItems = replaced
    return made


def _root_stack_items(stage: Usd.Stage, path: Sdf.Path, arc: str) -> list:
    """The references (or payloads) the root layer stack composes at
    ``path``, as Pcp composes them: each layer's list op applied weakest
    first, asset paths anchored at the layer that authored them and layer
    offsets mapped to the root layer, so they mean the same from the
    session layer."""
    items: list = []
    for layer in reversed(stage.GetLayerStack(includeSessionLayers=True)):
        spec = layer.GetPrimAtPath(path)
        if not spec:
            continue
        authored = spec.referenceList if arc == "references" else spec.payloadList
        offset = stage.GetEditTargetForLocalLayer(layer).GetMapFunction().timeOffset
        op = Sdf.ReferenceListOp() if arc == "references" else Sdf.PayloadListOp()
        if authored.isExplicit:
            op.explicitItems = [_anchored(i, layer, offset) for i in authored.explicitItems]
        else:
            for name in _LIST_FIELDS[1:]:
                values = getattr(authored, name)
                if values:
                    setattr(op, name, [_anchored(i, layer, offset) for i in values])
        items = list(op.ApplyOperations(items))
    return items


def _spec_items(spec: Sdf.PrimSpec, arc: str) -> Iterable:
    authored = spec.referenceList if arc == "references" else spec.payloadList
    for name in _LIST_FIELDS:
        if name != "deletedItems":
            yield from getattr(authored, name)


def _anchored(item: Any, layer: Sdf.Layer, offset: Sdf.LayerOffset) -> Any:
    """``item`` with its asset path anchored at ``layer`` and its offset
    mapped through ``offset`` (the layer's offset to the root layer)."""
    asset = item.assetPath
    if asset:
        asset = layer.ComputeAbsolutePath(asset)
    layer_offset = offset * item.layerOffset
    if isinstance(item, Sdf.Payload):
        return Sdf.Payload(asset, item.primPath, layer_offset)
    return Sdf.Reference(asset, item.primPath, layer_offset, item.customData)


def _retargeted(item: Any, asset: str) -> Any:
    if isinstance(item, Sdf.Payload):
        return Sdf.Payload(asset, item.primPath, item.layerOffset)
    return Sdf.Reference(asset, item.primPath, item.layerOffset, item.customData)


def _document_of(item: Any) -> str:
    asset = item.assetPath.split(":SDF_FORMAT_ARGS:")[0]
    return _normalized(asset) if asset and is_mtlx(asset) else ""


def _normalized(asset: str) -> str:
    asset = asset.split(":SDF_FORMAT_ARGS:")[0]
    return asset if "://" in asset else os.path.normpath(os.path.abspath(asset))


def is_mtlx(asset: str) -> bool:
    """True for an asset path naming a MaterialX document."""
    return asset.split(":SDF_FORMAT_ARGS:")[0].lower().endswith(".mtlx")


def first_asset(message: str) -> str:
    """The first ``@asset@`` a Pcp error message names, without file-format
    arguments."""
    match = _ASSET.search(message)
    return match.group(1).split(":SDF_FORMAT_ARGS:")[0] if match else ""


def error_site(error: Any) -> str:
    """The prim path a Pcp error was found at (its root site's path)."""
    site = str(getattr(error, "rootSite", ""))
    match = re.search(r"<([^>]*)>\s*$", site)
    return match.group(1) if match else site


__all__ = ["MATERIALS_PATH", "SDF_VALUE_TYPES", "Substitution", "read_document",
           "translate_document", "substitute_mtlx_documents", "report_substitutions",
           "substitutions", "is_substituted", "is_mtlx", "first_asset", "error_site"]
