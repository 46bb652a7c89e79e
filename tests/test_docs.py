"""The documentation pages exist, usage.md lists every scene key, README names the test command."""
import re

import pytest

from conftest import ROOT
from ngfpetsc.scene import SCHEMA

PAGES = ("model.md", "numerics.md", "usage.md", "verification.md", "robustness.md", "solvers.md",
         "accuracy.md", "validation.md", "architecture.md", "history.md")


@pytest.mark.parametrize("page", PAGES)
def test_docs_page_exists(page):
    path = ROOT / "docs" / page
    assert path.is_file(), f"docs/{page} is missing"
    assert path.read_text().strip(), f"docs/{page} is empty"


def test_usage_mentions_every_scene_key():
    text = (ROOT / "docs" / "usage.md").read_text()
    missing = [f"{section}.{key}" for section, keys in SCHEMA.items() for key in keys
               if not re.search(rf"(?<![\w.]){re.escape(section)}\.{re.escape(key)}(?![\w])", text)]
    assert not missing, f"docs/usage.md does not mention: {', '.join(missing)}"


def test_readme_gives_the_test_command():
    assert "./dev test" in (ROOT / "README.md").read_text()


def test_solvers_page_quotes_the_committed_benchmark_table():
    """docs/solvers.md's benchmark table is runs/bench/summary.py's summary.md, written from the
    committed bench.json and stages.json: a rerun benchmark must reach the page."""
    import json
    import sys
    sys.path.insert(0, str(ROOT / "runs" / "bench"))
    try:
        import summary
    finally:
        sys.path.pop(0)
    results = ROOT / "runs" / "bench" / "results"
    rows = summary.rows(json.loads((results / "bench.json").read_text()),
                        json.loads((results / "stages.json").read_text()))
    assert (results / "summary.md").read_text().splitlines()[2:] == rows
    page = (ROOT / "docs" / "solvers.md").read_text().splitlines()
    stale = [r for r in rows if r not in page]
    assert not stale, f"docs/solvers.md lacks benchmark rows (rerun runs/bench/summary.py): {stale}"
