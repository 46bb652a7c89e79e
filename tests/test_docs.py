"""The documentation pages exist, usage.md lists every scene key, README names the test command,
the pages quote the committed result tables."""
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


QUOTED_TABLES = [   # (page, a result file whose table the page quotes whole)
    ("solvers.md", "runs/bench/results/summary.md"),
    ("robustness.md", "runs/stress/results/matrix.md"),
    ("accuracy.md", "runs/accuracy/results/w142.md"),
    ("accuracy.md", "runs/accuracy/results/w19.md"),
]


@pytest.mark.parametrize("page, result", QUOTED_TABLES)
def test_a_page_quotes_the_committed_result_table(page, result):
    """A rerun study's table must reach the page that quotes it: every row of the committed
    file's tables is on the page as written."""
    rows = [ln for ln in (ROOT / result).read_text().splitlines() if ln.startswith("| ")]
    assert rows, f"{result} has no table"
    text = set((ROOT / "docs" / page).read_text().splitlines())
    stale = [r for r in rows if r not in text]
    assert not stale, f"docs/{page} lacks rows of {result} (copy them from it): {stale[:3]}"


def test_the_benchmark_summary_is_the_committed_benchmark():
    """runs/bench/results/summary.md (quoted by docs/solvers.md) is runs/bench/summary.py's
    table of the committed bench.json and stages.json: rerun it after the benchmark."""
    import json
    from conftest import load_script
    summary = load_script("runs/bench/summary.py")
    results = ROOT / "runs" / "bench" / "results"
    rows = summary.rows(json.loads((results / "bench.json").read_text()),
                        json.loads((results / "stages.json").read_text()))
    committed = (results / "summary.md").read_text().splitlines()
    assert committed == [summary.HEADER, summary.RULE] + rows
