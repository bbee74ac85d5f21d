"""Run every ``benchmarks/bench_*.py`` and write its results as JSON.

Each module exposes ``run() -> dict`` (JSON-serialisable, units in key names). Results go
to ``<out>/<area>.json`` and a combined ``<out>/all.json`` with machine information.
Usage: ``python benchmarks/run.py [--out DIR] [--only AREA ...]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # shared helpers (_timing) for the bench files


def machine() -> dict:
    import numpy as np
    import scipy

    return {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count(),
            "numpy": np.__version__, "scipy": scipy.__version__,
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--only", nargs="*", default=None, help="areas to run (e.g. foundation sensing)")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    combined = {"machine": machine(), "results": {}}
    failed = []
    for path in sorted(HERE.glob("bench_*.py")):
        area = path.stem[len("bench_"):]
        if a.only and area not in a.only:
            continue
        spec = importlib.util.spec_from_file_location(f"bench_{area}", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        print(f"[bench] {area} ...", flush=True)
        t0 = time.perf_counter()
        try:
            spec.loader.exec_module(mod)
            res = mod.run()
        except Exception as err:  # a failing benchmark is reported, the others still run
            res = {"error": f"{type(err).__name__}: {err}"}
            failed.append(area)
        res["bench_wall_s"] = time.perf_counter() - t0
        (out / f"{area}.json").write_text(json.dumps(res, indent=2) + "\n")
        combined["results"][area] = res
        print(json.dumps(res, indent=2), flush=True)
    (out / "all.json").write_text(json.dumps(combined, indent=2) + "\n")
    print(f"[bench] wrote {out}/", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
