"""The README keeps up with the code: its option table is the parsers' own."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("readme_options", ROOT / "tools" / "readme_options.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_lists_every_option_of_every_command():
    text = (ROOT / "README.md").read_text()
    assert _tool().render(text) == text, "README.md's option table is stale: run python tools/readme_options.py"


def test_readme_links_point_at_files_in_the_repository():
    import re

    text = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (ROOT / target).exists(), f"README.md links to {target}, which is not in the repository"
