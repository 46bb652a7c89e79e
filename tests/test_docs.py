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


QUOTED_TABLES = [   # (page, a result file whose tables the page quotes whole, how many: all)
    ("solvers.md", "runs/bench/results/summary.md", None),
    ("robustness.md", "runs/stress/results/matrix.md", None),
    ("accuracy.md", "runs/accuracy/results/w142.md", None),
    ("accuracy.md", "runs/accuracy/results/w19.md", None),
    ("numerics.md", "runs/bench/results/paper_phases.md", 1),
]


def table_rows(text: str, tables: int | None = None) -> list[str]:
    """The rows of the first ``tables`` Markdown tables of ``text`` (every table: None)."""
    rows, seen, inside = [], 0, False
    for line in text.splitlines():
        if line.startswith("| "):
            if not inside:
                seen, inside = seen + 1, True
                if tables is not None and seen > tables:
                    break
            rows.append(line)
        elif line.startswith("|---"):
            rows.append(line)
        else:
            inside = False
    return rows


def test_table_rows_takes_the_first_tables():
    text = "a\n| x |\n|---|\n| 1 |\n\nb\n| y |\n|---|\n"
    assert table_rows(text, 1) == ["| x |", "|---|", "| 1 |"]
    assert table_rows(text) == ["| x |", "|---|", "| 1 |", "| y |", "|---|"]


@pytest.mark.parametrize("page, result, tables", QUOTED_TABLES)
def test_a_page_quotes_the_committed_result_table(page, result, tables):
    """A rerun study's table must reach the page that quotes it: every row of the committed
    file's tables (the first ``tables`` of them) is on the page as written."""
    rows = [r for r in table_rows((ROOT / result).read_text(), tables) if r.startswith("| ")]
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
