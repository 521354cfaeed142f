"""The first-image benchmark measures what it says (issue 14): three cache
states in fresh processes, the warm one compiling nothing from scratch."""
from __future__ import annotations

from pathlib import Path

from lightspeed.cli import main
from lightspeed.first_image_benchmark import STATES, measure

QUAD = '''#usda 1.0
def Mesh "Card" {
    int[] faceVertexCounts = [4]
    int[] faceVertexIndices = [0, 1, 3, 2]
    point3f[] points = [(-1, -1, 0), (1, -1, 0), (-1, 1, 0), (1, 1, 0)]
}
'''


def test_first_image_benchmark_reports_each_cache_state_and_warm_compiles_nothing(
        tmp_path: Path, capsys):
    stage = tmp_path / "card.usda"
    stage.write_text(QUAD)
    assert main(["bake", str(stage), "--res", "32x24", "--samples", "1", "--json"]) == 0
    capsys.readouterr()
    states = measure(str(stage), samples=1, resolution="32x24", repeat=1)
    assert tuple(states) == STATES
    for row in states.values():
        assert 0 < row["coarse_seconds"] <= row["final_seconds"] <= row["wall_seconds"]
        assert row["programs"][0] > 0
    assert states["cache off"]["entries_added"] == [None]  # no cache to count
    assert states["cache empty"]["entries_added"][0] > 0
    assert states["cache warm"]["entries_added"] == [0]
