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


def test_readme_library_example_runs():
    """The README's Python example runs as printed (its output is not pinned: it is an example)."""
    import contextlib
    import io
    import re

    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README.md has no Python example"
    with contextlib.redirect_stdout(io.StringIO()):
        for code in blocks:
            exec(compile(code, "README.md", "exec"), {})
