"""The result tables in the docs and README are generated from the committed JSON, not typed."""

import json
from pathlib import Path

from sim_render.harness.table1 import failures_markdown, table_markdown

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def _block(md: str) -> list[str]:
    """The table lines of a generated Markdown text (what the README must contain verbatim)."""
    return [ln for ln in md.splitlines() if ln.startswith("|")]


def test_table1_in_the_docs_and_readme_is_the_generated_one():
    table = json.loads((RESULTS / "table1_full.json").read_text())
    assert table["scale"]["name"] == "full"
    page = (ROOT / "docs" / "results.md").read_text()
    for line in _block(table_markdown(table)) + _block(failures_markdown(table["failures"])):
        assert line in page, line
    readme = (ROOT / "README.md").read_text()
    for line in _block(table_markdown(table)):
        assert line in readme, line


def test_readme_is_for_users():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 15_000
    assert readme.index("make demo") < readme.index("make test") < 400


def test_the_committed_table_measures_every_row_with_vision_from_both_placements():
    table = json.loads((RESULTS / "table1_full.json").read_text())
    for row in table["rows"]:
        assert row["vision_visible"]["episodes"] == 300, row["method"]
        assert row["vision_anywhere"]["episodes"] == 300, row["method"]
        assert row["uses_rule"] == (row["method"] in ("rule", "default_rule"))


def test_committed_results_record_the_command_and_commit_that_wrote_them():
    for path in sorted(RESULTS.glob("*.json")):
        prov = json.loads(path.read_text())["provenance"]
        assert prov["command"].startswith("lfe "), path
        assert len(prov["commit"]) == 40 and int(prov["commit"], 16) >= 0, path


def test_learning_curves_are_drawn_from_every_learned_row():
    import cv2

    table = json.loads((RESULTS / "table1_full.json").read_text())
    drawn = [r["method"] for r in table["rows"] if r.get("curve")]
    assert set(drawn) == {
        "default", "previous", "paper", "split", "gaussian", "lean", "ppo", "dqn",
    }  # fmt: skip
    img = cv2.imread(str(RESULTS / "learning_curves.png"))
    assert img is not None and img.shape[:2] == (605, 990)
    assert "results/learning_curves.png" in (ROOT / "docs" / "results.md").read_text()


def test_robustness_tables_in_the_docs_are_the_generated_ones():
    from sim_render.harness.robustness import markdown

    report = json.loads((RESULTS / "robustness_base.json").read_text())
    page = (ROOT / "docs" / "robustness.md").read_text()
    for line in _block(markdown(report)):
        assert line in page, line
    assert set(report["lines"]) >= {"proposed/raw", "qlearn/raw", "ppo/raw"}
    assert all(report["base_level"][ln]["episodes"] == 200 for ln in report["lines"])
