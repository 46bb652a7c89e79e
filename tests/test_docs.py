"""The documentation pages exist, usage.md lists every scene key, README names the test command."""
import re

import pytest

from conftest import ROOT
from ngfpetsc.scene import SCHEMA

PAGES = ("model.md", "numerics.md", "usage.md", "verification.md", "robustness.md", "solvers.md",
         "accuracy.md", "validation.md", "architecture.md")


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
