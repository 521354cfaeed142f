"""Every MaterialX value-node definition against MaterialX's own GLSL.

docs/architecture.md section 3.2 (front-end 2); issue 15's independent
oracle for pattern nodes.  The definitions come from the library
(`value_definitions()`: every definition whose outputs are values, not a
hand-picked list); each one's lowering into our IR runs on numpy and on our
GLSL and is compared with the shader MaterialX's generator writes for it
(`tests/materialx_oracle.py` explains the data, the tolerances and the
sensitivity allowance).  A definition the project does not lower
(`materialx_frontend.definition_support`: `materialx_nodes.unsupported_reason`
for it or for a node of its library graph) is skipped with that reason;
every other one must match.  The last test prints the coverage - "N of M node
definitions pass" and each exclusion with its reason - and writes it as
markdown to ``build/materialx_coverage.md``.

Select single definitions by id: ``pytest tests/test_materialx_nodes.py -k ND_add_``.
"""
from __future__ import annotations

import dataclasses

import pytest

import materialx_oracle as oracle
from materialx_oracle import value_definitions

DEFINITIONS = value_definitions()


@pytest.fixture(scope="module", autouse=True)
def shared_oracle():
    """One GL context and MaterialX generator for the module."""
    yield
    oracle.release_oracle()


@pytest.mark.parametrize("name", [d.name for d in DEFINITIONS])
def test_definition_matches_materialx(name):
    result = oracle.check_definition(name)
    if result.status == "skip":
        pytest.skip(result.reason)
    assert result.passed, result.describe()


def test_oracle_catches_wrong_implementations(monkeypatch):
    """Proof by breaking: an ``add`` off by 0.1% and an ``ifgreater`` that
    takes ties as greater (the real ``ifgreatereq``) fail, on numpy and on
    our GLSL; the registry is restored and the broken results forgotten."""
    from lightspeed.specialize import materialx_nodes
    from lightspeed.specialize.materialx_library import node_definition

    add = materialx_nodes.implementation_for(node_definition("ND_add_color3"))
    ifgreatereq = materialx_nodes.implementation_for(node_definition("ND_ifgreatereq_float"))
    if add is None or ifgreatereq is None:
        pytest.skip("add / ifgreatereq are not implemented")

    def ties_as_greater(c):  # ifgreater lowered as the ifgreatereq of the same types
        twin = node_definition(c.definition.name.replace("ifgreater", "ifgreatereq"))
        return ifgreatereq(dataclasses.replace(c, definition=twin))

    monkeypatch.setitem(materialx_nodes.NODE_IMPLEMENTATIONS, "add",
                        lambda c: {"out": add(c)["out"] * 1.001})
    monkeypatch.setitem(materialx_nodes.NODE_IMPLEMENTATIONS, "ifgreater", ties_as_greater)
    shared = oracle.oracle()
    try:
        for name in ("ND_add_color3", "ND_ifgreater_float"):
            result = shared.check(name)
            assert result.status == "fail", result.describe()
            failing = {comp.backend for _, comp in result.comparisons if not comp.ok}
            assert failing == {"numpy", "glsl"}, result.describe()
    finally:
        for name in ("ND_add_color3", "ND_ifgreater_float"):
            shared.results.pop(name, None)


def test_coverage_summary(capsys):
    """Prints and writes the coverage table (checking whatever the
    parametrized tests did not, e.g. under ``-k summary``)."""
    results = oracle.check_all(DEFINITIONS)
    assert len(results) >= len(DEFINITIONS)
    results = {d.name: results[d.name] for d in DEFINITIONS}
    path = oracle.write_coverage_markdown(results)
    with capsys.disabled():
        print("\n" + oracle.coverage_text(results))
        print(f"(markdown: {path})")
    headline = oracle.coverage_headline(results)
    assert headline.startswith("MaterialX pattern nodes: ")
    assert f"of {len(DEFINITIONS)} node definitions pass" in headline
