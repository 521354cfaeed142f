"""``.mtlx`` documents referenced from USD layers compose without usdMtlx.

usd-core has no MaterialX file-format plugin; `delegate.mtlx_documents`
translates each referenced document into UsdShade prims in an in-memory
layer (usdMtlx's ``/MaterialX/Materials/<name>`` layout) and substitutes it
for the failed arc through the session layer, so the stage composes as a full
USD build composes it (docs/architecture.md section 3.2, front-end 2).
"""

from __future__ import annotations

import gc
import os
from pathlib import Path

import pytest
from pxr import Gf, Sdf, Usd, UsdShade

from lightspeed.delegate import mtlx_documents
from lightspeed.delegate.mtlx_documents import substitutions, translate_document
from lightspeed.delegate.stage_loading import check_composition, open_stage
from lightspeed.specialize.diagnostics import Diagnostics, InputError

USD_WG = Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "usd-wg"
TEXTURE_COORDINATES = (USD_WG / "test_assets" / "TextureCoordinateTest"
                       / "TextureCoordinateTestMaterialX.usda")
TEXTURED = ("BottomLeftMat", "BottomRightMat", "TopLeftMat", "TopRightMat")

DOCUMENT = """<?xml version="1.0"?>
<materialx version="1.39" colorspace="lin_rec709">
  <nodegraph name="tinted" fileprefix="textures/">
    <input name="tint" type="color3" value="0.5, 0.25, 1.0" colorspace="srgb_texture" />
    <image name="tex" type="color3">
      <input name="file" type="filename" value="wood.png" colorspace="srgb_texture" />
      <input name="uaddressmode" type="string" value="clamp" />
      <input name="frameoffset" type="integer" value="3" />
    </image>
    <multiply name="mul" type="color3">
      <input name="in1" type="color3" nodename="tex" />
      <input name="in2" type="color3" interfacename="tint" />
    </multiply>
    <transformmatrix name="xf" type="vector3">
      <input name="in" type="vector3" value="1, 2, 3" />
      <input name="mat" type="matrix44"
             value="1,0,0,0, 0,1,0,0, 0,0,1,0, 5,6,7,1" />
    </transformmatrix>
    <output name="out_color" type="color3" nodename="mul" />
  </nodegraph>
  <constant name="rough" type="float">
    <input name="value" type="float" value="0.3" />
  </constant>
  <standard_surface name="SurfA" type="surfaceshader">
    <input name="base_color" type="color3" nodegraph="tinted" output="out_color" />
    <input name="specular_roughness" type="float" nodename="rough" />
    <input name="thin_walled" type="boolean" value="true" />
  </standard_surface>
  <surfacematerial name="MatA" type="material">
    <input name="surfaceshader" type="surfaceshader" nodename="SurfA" />
  </surfacematerial>
  <standard_surface name="SurfB" type="surfaceshader">
    <input name="base" type="float" value="0.9" />
    <input name="base_color" type="color3" value="0.8, 0.1, 0.1" />
  </standard_surface>
  <surfacematerial name="MatB" type="material">
    <input name="surfaceshader" type="surfaceshader" nodename="SurfB" />
  </surfacematerial>
</materialx>
"""

# The root payloads MatB; its sublayer (one folder down) references MatA next
# to another layer's prim; a referenced asset references the whole document
# (an arc outside the root layer stack).
ROOT = """#usda 1.0
(
    subLayers = [@./layers/shading.usda@]
)
def "World"
{
    def "MatB" (
        prepend payload = @./looks/doc.mtlx@</MaterialX/Materials/MatB>
    )
    {
    }
}
def "Asset" (
    references = @./asset.usda@</Asset>
)
{
}
"""
SHADING = """#usda 1.0
over "World"
{
    def "MatA" (
        prepend references = [
            @./extra.usda@</Extra>,
            @../looks/doc.mtlx@</MaterialX/Materials/MatA>,
        ]
    )
    {
    }
}
"""
EXTRA = '#usda 1.0\ndef "Extra"\n{\n    custom string note = "kept"\n}\n'
ASSET = """#usda 1.0
def "Asset"
{
    def "Looks" (
        references = @./looks/doc.mtlx@</MaterialX/Materials>
    )
    {
    }
}
"""


def surface_shader(material: UsdShade.Material) -> tuple[UsdShade.Shader, str]:
    """The ``mtlx`` surface source (``ComputeSurfaceSource`` takes one render
    context in some USD releases and a list in others)."""
    try:
        shader, output, _ = material.ComputeSurfaceSource(["mtlx"])
    except Exception:  # Boost.Python.ArgumentError
        shader, output, _ = material.ComputeSurfaceSource("mtlx")
    return shader, output


def producer(shader: UsdShade.Shader, name: str) -> Usd.Attribute:
    """The attribute that produces input ``name`` through any node graphs."""
    [attribute] = UsdShade.Utils.GetValueProducingAttributes(shader.GetInput(name))
    return attribute


def write_project(folder: Path) -> Path:
    (folder / "looks" / "textures").mkdir(parents=True)
    (folder / "layers").mkdir()
    (folder / "looks" / "doc.mtlx").write_text(DOCUMENT)
    (folder / "looks" / "textures" / "wood.png").write_bytes(b"")
    (folder / "layers" / "shading.usda").write_text(SHADING)
    (folder / "layers" / "extra.usda").write_text(EXTRA)
    (folder / "asset.usda").write_text(ASSET)
    root = folder / "root.usda"
    root.write_text(ROOT)
    return root


def disk_state(folder: Path) -> dict[str, bytes]:
    return {str(p): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# -- the usd-wg asset -----------------------------------------------------------


@pytest.fixture(scope="module")
def texture_coordinates():
    if not TEXTURE_COORDINATES.is_file():
        pytest.skip(f"usd-wg test assets not found at {USD_WG} (absent in this clone)")
    diagnostics = Diagnostics()
    before = disk_state(TEXTURE_COORDINATES.parent)
    stage = open_stage(TEXTURE_COORDINATES, diagnostics)
    return stage, diagnostics, before


def test_usd_wg_materialx_reference_composes_without_composition_warnings(texture_coordinates):
    stage, diagnostics, _ = texture_coordinates
    assert diagnostics.by_category("composition") == []
    assert stage.GetCompositionErrors() == []
    [note] = diagnostics.by_category("materialx-document")
    assert note.where == "/Asset/Materials/MaterialX/Materials"
    assert "TextureCoordinateTest.mtlx" in note.message
    [substitution] = substitutions(stage)
    assert substitution.arc == "references"
    assert substitution.document == str(TEXTURE_COORDINATES.parent / "TextureCoordinateTest.mtlx")


def test_usd_wg_back_plane_is_a_standard_surface_material(texture_coordinates):
    stage, _, _ = texture_coordinates
    prim = stage.GetPrimAtPath("/Asset/Materials/MaterialX/Materials/BackPlaneMat")
    assert prim.IsA(UsdShade.Material)
    shader, output = surface_shader(UsdShade.Material(prim))
    assert output == "out"
    assert shader.GetIdAttr().Get() == "ND_standard_surface_surfaceshader"
    assert shader.GetInput("base_color").Get() == pytest.approx(Gf.Vec3f(0.16, 0.16, 0.16))
    assert shader.GetInput("base").Get() == 1.0


def test_usd_wg_textured_materials_read_the_png_next_to_the_document(texture_coordinates):
    stage, _, _ = texture_coordinates
    png = TEXTURE_COORDINATES.parent / "TextureCoordinateTemplate.png"
    for name in TEXTURED:
        material = UsdShade.Material(
            stage.GetPrimAtPath(f"/Asset/Materials/MaterialX/Materials/{name}"))
        shader, _ = surface_shader(material)
        # A node graph inside the material, so the material is self-contained.
        [source], _ = shader.GetInput("base_color").GetConnectedSources()
        assert source.source.GetPrim().IsA(UsdShade.NodeGraph)
        assert source.source.GetPath().GetParentPath() == material.GetPath()
        image = UsdShade.Shader(producer(shader, "base_color").GetPrim())
        assert image.GetIdAttr().Get() == "ND_image_color3"
        assert os.path.samefile(image.GetInput("file").Get().resolvedPath, png)


def test_usd_wg_layers_on_disk_are_untouched(texture_coordinates):
    stage, _, before = texture_coordinates
    assert disk_state(TEXTURE_COORDINATES.parent) == before
    assert not any(layer.dirty for layer in stage.GetUsedLayers() if not layer.anonymous)


# -- a document written here -----------------------------------------------------


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mtlx_project")
    root = write_project(folder)
    before = disk_state(folder)
    diagnostics = Diagnostics()
    stage = open_stage(root, diagnostics)
    return folder, stage, diagnostics, before


def test_references_and_payloads_to_a_document_compose(project):
    folder, stage, diagnostics, _ = project
    assert diagnostics.by_category("composition") == []
    # The arc inside asset.usda stays failed (the session layer cannot remove
    # it), but is not reported: its translation is composed in its place.
    [nested] = stage.GetCompositionErrors()
    assert "asset.usda" in str(nested) and "</Asset/Looks>" in str(nested.rootSite)
    notes = {w.where for w in diagnostics.by_category("materialx-document")}
    assert notes == {"/World/MatA", "/World/MatB", "/Asset/Looks"}
    for path in ("/World/MatA", "/World/MatB", "/Asset/Looks/MatA", "/Asset/Looks/MatB"):
        assert stage.GetPrimAtPath(path).IsA(UsdShade.Material), path
    # The payload is loaded like the stage's others.
    assert stage.GetPrimAtPath("/World/MatB").IsLoaded()
    # One translation per document, shared by its three arcs.
    assert len({s.layer for s in substitutions(stage)}) == 1
    assert {s.document for s in substitutions(stage)} == {str(folder / "looks" / "doc.mtlx")}


def test_checking_the_opened_stage_again_names_the_substitutions(project):
    # The sync checks a stage it is handed (the preview's): the nested arc's
    # error stays silent, and each substitution is named again.
    _, stage, _, _ = project
    diagnostics = Diagnostics()
    check_composition(stage, diagnostics)
    assert diagnostics.by_category("composition") == []
    assert {w.where for w in diagnostics.by_category("materialx-document")} == {
        "/World/MatA", "/World/MatB", "/Asset/Looks"}


def test_the_arcs_other_items_are_kept_in_order(project):
    folder, stage, _, _ = project
    spec = stage.GetSessionLayer().GetPrimAtPath("/World/MatA")
    assert spec.referenceList.isExplicit
    extra, translated = spec.referenceList.explicitItems
    assert extra.assetPath == str(folder / "layers" / "extra.usda")
    assert extra.primPath == Sdf.Path("/Extra")
    assert translated.assetPath.startswith("anon:")
    assert translated.primPath == Sdf.Path("/MaterialX/Materials/MatA")
    assert stage.GetPrimAtPath("/World/MatA").GetAttribute("note").Get() == "kept"


def test_material_network_values_and_connections(project):
    folder, stage, _, _ = project
    material = UsdShade.Material(stage.GetPrimAtPath("/World/MatA"))
    shader, output = surface_shader(material)
    assert shader.GetPath() == Sdf.Path("/World/MatA/SurfA")
    assert (output, shader.GetIdAttr().Get()) == ("out", "ND_standard_surface_surfaceshader")
    assert shader.GetInput("thin_walled").Get() is True
    # A top-level node the shader reads is written inside the material.
    rough = UsdShade.Shader(producer(shader, "specular_roughness").GetPrim())
    assert rough.GetPath() == Sdf.Path("/World/MatA/rough")
    assert rough.GetIdAttr().Get() == "ND_constant_float"
    assert rough.GetInput("value").Get() == pytest.approx(0.3)
    # base_color <- node graph output <- multiply(image, interface input).
    graph = UsdShade.NodeGraph(stage.GetPrimAtPath("/World/MatA/tinted"))
    [source], _ = shader.GetInput("base_color").GetConnectedSources()
    assert (source.source.GetPath(), source.sourceName) == (graph.GetPath(), "out_color")
    multiply = UsdShade.Shader(producer(shader, "base_color").GetPrim())
    assert multiply.GetPath() == graph.GetPath().AppendChild("mul")
    assert multiply.GetIdAttr().Get() == "ND_multiply_color3"
    [tint], _ = multiply.GetInput("in2").GetConnectedSources()
    assert (tint.source.GetPath(), tint.sourceName) == (graph.GetPath(), "tint")
    assert tint.sourceType == UsdShade.AttributeType.Input
    tint_input = graph.GetInput("tint")
    assert tint_input.Get() == pytest.approx(Gf.Vec3f(0.5, 0.25, 1.0))
    assert tint_input.GetAttr().GetColorSpace() == "srgb_texture"
    # The image: file under the graph's fileprefix, anchored at the document.
    image = UsdShade.Shader(stage.GetPrimAtPath(graph.GetPath().AppendChild("tex")))
    assert image.GetIdAttr().Get() == "ND_image_color3"
    [in1], _ = multiply.GetInput("in1").GetConnectedSources()
    assert (in1.source.GetPath(), in1.sourceName) == (image.GetPath(), "out")
    file_attr = image.GetInput("file").GetAttr()
    assert file_attr.Get().path == str(folder / "looks" / "textures" / "wood.png")
    assert file_attr.GetColorSpace() == "srgb_texture"
    assert file_attr.GetVariability() == Sdf.VariabilityUniform  # uniform in ND_image_color3
    assert image.GetInput("uaddressmode").Get() == "clamp"
    assert image.GetInput("frameoffset").Get() == 3
    transform = UsdShade.Shader(stage.GetPrimAtPath(graph.GetPath().AppendChild("xf")))
    matrix = transform.GetInput("mat").Get()
    assert isinstance(matrix, Gf.Matrix4d)
    assert matrix.ExtractTranslation() == Gf.Vec3d(5, 6, 7)
    assert transform.GetInput("in").Get() == Gf.Vec3f(1, 2, 3)


def test_second_material_and_inherited_colour_space(project):
    _, stage, _, _ = project
    shader, _ = surface_shader(UsdShade.Material(stage.GetPrimAtPath("/World/MatB")))
    assert shader.GetPath() == Sdf.Path("/World/MatB/SurfB")
    base_color = shader.GetInput("base_color")
    assert base_color.Get() == pytest.approx(Gf.Vec3f(0.8, 0.1, 0.1))
    # The document's colour space applies to colour values without their own.
    assert base_color.GetAttr().GetColorSpace() == "lin_rec709"
    assert not shader.GetInput("base").GetAttr().HasColorSpace()  # floats have none
    # Each material holds only its own network.
    assert [c.GetName() for c in stage.GetPrimAtPath("/World/MatB").GetChildren()] == ["SurfB"]


def test_the_project_on_disk_is_untouched(project):
    folder, stage, _, before = project
    assert disk_state(folder) == before
    assert not any(layer.dirty for layer in stage.GetUsedLayers() if not layer.anonymous)


def test_translations_live_as_long_as_the_stage(tmp_path):
    root = write_project(tmp_path)
    stage = open_stage(root)
    session = stage.GetSessionLayer().identifier
    assert session in mtlx_documents._RECORDS
    # Recomposing the arcs (deactivate, reactivate) finds the layer again.
    prim = stage.GetPrimAtPath("/World/MatA")
    prim.SetActive(False)
    gc.collect()
    prim.SetActive(True)
    assert stage.GetPrimAtPath("/World/MatA/SurfA").IsA(UsdShade.Shader)
    del stage, prim
    gc.collect()
    open_stage(root)  # the next substitution drops the expired stage's record
    assert session not in mtlx_documents._RECORDS


# -- problems --------------------------------------------------------------------


def test_an_unparsable_document_is_an_error_naming_it(tmp_path):
    root = write_project(tmp_path)
    bad = tmp_path / "looks" / "doc.mtlx"
    bad.write_text('<?xml version="1.0"?>\n<materialx version="1.39">\n<nodegraph name="g">\n')
    with pytest.raises(InputError) as error:
        open_stage(root)
    assert error.value.where == str(bad)
    assert "doc.mtlx" in str(error.value)


def test_a_missing_document_is_an_error_naming_it(tmp_path):
    root = write_project(tmp_path)
    missing = tmp_path / "looks" / "doc.mtlx"
    missing.unlink()
    with pytest.raises(InputError) as error:
        open_stage(root)
    assert error.value.where == str(missing)


def test_validation_problems_are_warnings_naming_the_document(tmp_path):
    document = tmp_path / "odd.mtlx"
    document.write_text(
        '<?xml version="1.0"?>\n<materialx version="1.39">\n'
        '  <mystery_node name="m" type="float" />\n'
        '  <standard_surface name="S" type="surfaceshader">\n'
        '    <input name="base" type="float" value="not a number" />\n'
        '    <input name="specular" type="float" nodename="m" />\n'
        '  </standard_surface>\n'
        '  <surfacematerial name="M" type="material">\n'
        '    <input name="surfaceshader" type="surfaceshader" nodename="S" />\n'
        '  </surfacematerial>\n</materialx>\n')
    diagnostics = Diagnostics()
    layer = translate_document(str(document), diagnostics)
    warnings = diagnostics.by_category("materialx-document")
    assert warnings and all(w.where == str(document) for w in warnings)
    messages = " ".join(w.message for w in warnings)
    assert "validation" in messages and "mystery_node" in messages
    # What can be translated still is.
    assert layer.GetPrimAtPath("/MaterialX/Materials/M/S")
    assert not layer.GetAttributeAtPath("/MaterialX/Materials/M/m.info:id")


def test_a_stage_without_materialx_documents_is_left_alone(tmp_path):
    root = tmp_path / "plain.usda"
    root.write_text('#usda 1.0\ndef Xform "World" {}\n')
    stage = open_stage(root)
    assert substitutions(stage) == []
    assert stage.GetSessionLayer().GetPrimAtPath("/World") is None
