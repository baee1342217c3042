"""``lfe demo`` at a tiny scale: both maps built, both replayed, both figures printed."""

import json

import pytest

pytestmark = pytest.mark.slow  # two builds and eight rendered episodes


def test_the_demo_builds_and_replays_the_map_over_memory_too(tmp_path):
    from lfe_tools.experiments.demo import format_demo, run_demo

    res = run_demo(
        tmp_path / "demo", starts=8, levels=2, episodes=2, record=1, table=False, say=lambda s: None
    )
    plain = json.loads((tmp_path / "demo" / "state_map.json").read_text())
    memory = json.loads((tmp_path / "demo" / "state_map_memory.json").read_text())
    assert memory["metadata"]["builder"]["memory"] is True
    assert "memory" not in plain["metadata"]["builder"]
    for kind in ("visible", "anywhere"):
        assert res["memory"]["replay"][kind]["episodes"] == 2
        assert res["replay"][kind]["episodes"] == 2
    text = format_demo(res)
    line = next(x for x in text.splitlines() if "without / with memory" in x)
    for kind in ("visible", "anywhere"):
        assert f"{kind} {res['replay'][kind]['success_rate']:.1%} / " in line
        assert f"/ {res['memory']['replay'][kind]['success_rate']:.1%}" in line
