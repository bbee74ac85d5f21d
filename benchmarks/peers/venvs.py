"""Create the peers' virtual environments under benchmarks/.peers/ (git-ignored), never in isci's.

Each peer gets its own venv built with the interpreter running the benchmark (``python -m
venv``) and the packages below, installed with pip from PyPI. A venv that exists and imports
its peer is reused; a failure is returned as a reason string, and the benchmark skips that peer.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / ".peers"

#: peer -> (pip install steps, import check). vlc-rm works only with these pins (issue 12);
#: it is published as development releases only, hence --pre, and installed without its own
#: (unpinned) dependency list so that the pins hold. vlppy declares no dependencies at all.
PEERS = {
    "vlc-rm": ([["luxpy==1.9.8", "numpy==1.24.4", "scipy==1.15.3", "matplotlib==3.10.9"],
                ["--no-deps", "--pre", "vlc-rm==0.1.dev196"]],
               "import vlc_rm.recursivemodel, vlc_rm.indoorenv"),
    "vlppy": ([["vlppy==0.1.16", "numpy", "scipy", "pandas", "openpyxl", "matplotlib"]],
              "import vlppy.model"),
}


def python_of(peer: str) -> Path:
    return ROOT / peer / "bin" / "python"


def _ok(py: Path, check: str) -> bool:
    return py.exists() and subprocess.run([str(py), "-c", check], capture_output=True).returncode == 0


def ensure(peer: str, timeout_s: float = 1800.0) -> tuple[Path | None, str]:
    """``(python, "")`` of a ready venv for ``peer``, or ``(None, reason)``."""
    steps, check = PEERS[peer]
    py = python_of(peer)
    if _ok(py, check):
        return py, ""
    try:
        if not py.exists():
            subprocess.run([sys.executable, "-m", "venv", str(ROOT / peer)], check=True, capture_output=True,
                           timeout=timeout_s)
        for args in steps:
            r = subprocess.run([str(py), "-m", "pip", "install", "--quiet", *args], capture_output=True, text=True,
                               timeout=timeout_s)
            if r.returncode != 0:
                tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
                return None, f"pip install {' '.join(args)} failed: {' | '.join(tail)}"
    except (OSError, subprocess.SubprocessError) as err:
        return None, f"could not create the venv: {type(err).__name__}: {err}"
    if not _ok(py, check):
        r = subprocess.run([str(py), "-c", check], capture_output=True, text=True)
        return None, f"installed but `{check}` fails: {r.stderr.strip().splitlines()[-1:]}"
    return py, ""
