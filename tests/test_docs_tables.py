"""The result tables in the docs and README are generated from the committed JSON, not typed."""

import json
from pathlib import Path

from lfe_vision.tools.reproduce import failures_markdown, table_markdown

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
