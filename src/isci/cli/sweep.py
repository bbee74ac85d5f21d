"""``isci sweep`` and ``isci sweep-report``: Monte-Carlo studies over random LED layouts.

Thin shells over :mod:`isci.sweep` (see ``docs/sweep.md``)::

    isci sweep [SCENARIO] --layouts N [--seed S] [--param NAME=V1,V2,...]...
               [--engine process|dask] [--workers W | --scheduler ADDRESS] --out DIR
    isci sweep --rerun DIR RUN_ID
    isci sweep-report DIR [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import progress
from ..errors import InputError
from ._common import add_set_option, check_output_dir, int_arg, overrides_from_args


#: = isci.sweep.engine.CONNECT_TIMEOUT_S (not imported: `isci --help` must not load pyarrow)
CONNECT_TIMEOUT_S = 5.0


def _positive_float(name: str):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise InputError(name, text, "must be a number") from None
        if not v > 0:
            raise InputError(name, v, "must be > 0")
        return v

    return conv


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo sweep over random LED layouts and parameter grids (Parquet output)",
        description="Run the paper pipeline (baseline regions, three modes, one trajectory) for N random "
        "LED layouts per parameter combination; one Parquet row per run. Resumable: rerun the same "
        "command to continue a killed sweep.",
    )
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML (default: the embedded paper scenario)")
    add_set_option(p)
    p.add_argument("--layouts", type=int_arg("--layouts", 1), metavar="N",
                   help="required (except with --rerun): random LED layouts per parameter combination, >= 1")
    p.add_argument("--seed", type=int_arg("--seed", 0), default=0, metavar="S", help="sweep seed, root of all per-run seeds (default 0)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="scenario field (dotted name) and its values; repeat for a grid")
    p.add_argument("--engine", choices=["process", "dask"], default=None,
                   help="process pool (default) or Dask distributed")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int_arg("--workers", 1), default=None, metavar="W",
                   help="local worker processes (default: CPU count); with --engine dask: LocalCluster size")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://host:8786 (implies --engine dask; default: none, "
                        "local workers)")
    p.add_argument("--connect-timeout", type=_positive_float("--connect-timeout"), default=CONNECT_TIMEOUT_S,
                   metavar="S", help="how long to wait for the --scheduler before giving up (exit 5), s")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="required (except with --rerun): sweep directory, created or resumed")
    p.add_argument("--chunk-rows", type=int_arg("--chunk-rows", 1), default=50, metavar="N",
                   help="rows per Parquet chunk (default 50)")
    p.add_argument("--flush-s", type=_positive_float("--flush-s"), default=10.0, metavar="S",
                   help="also write a chunk when buffered rows are this old, s (default 10)")
    p.add_argument("--pipeline", default="paper", choices=["paper", "stand-in", "office-day"],
                   help="'paper' (default), 'office-day' (one working day of an [office] floor per run, four "
                        "strategies; default scenario: the embedded examples/office.toml) or the synthetic "
                        "'stand-in' used to test the machinery")
    p.add_argument("--rerun", nargs=2, metavar=("DIR", "RUN_ID"), default=None,
                   help="recompute one stored row and compare it with the stored values (exit 1 if they differ)")
    p.set_defaults(handler=_sweep)

    r = subparsers.add_parser(
        "sweep-report",
        help="statistics, feasibility shares, paper percentiles and plots of a sweep",
        description="Median, IQR, 5th/95th percentiles of every metric per parameter combination, share "
        "of layouts where each mode is feasible, the percentile of each paper headline number, PNG plots.",
    )
    r.add_argument("dir", metavar="DIR", help="sweep directory")
    r.add_argument("--out", default=None, metavar="OUT", help="report directory (default DIR/report)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    r.set_defaults(handler=_report)


def _sweep(args: argparse.Namespace) -> int:
    from ..sweep import make_engine, rerun, run_sweep
    from ..sweep.spec import SweepSpec

    if args.rerun is not None:
        others = [n for n in ("layouts", "out", "scheduler") if getattr(args, n) is not None]
        if others or args.param or args.scenario or args.set:
            raise InputError("--rerun", " ".join(args.rerun), "takes only DIR RUN_ID (the sweep's spec is read from DIR)")
        directory, rid = args.rerun
        run_id = int_arg("RUN_ID", 0)(rid)
        return _rerun(directory, run_id, rerun, args)
    if args.layouts is None:
        raise InputError("--layouts", None, "is required (number of random layouts, >= 1)")
    if args.out is None:
        raise InputError("--out", None, "is required (sweep directory)")
    check_output_dir(args.out, "--out")
    engine = make_engine(args.engine, args.workers, args.scheduler, connect_timeout_s=args.connect_timeout)
    spec = SweepSpec.build(args.scenario, args.layouts, args.seed, args.param, args.pipeline,
                           overrides=overrides_from_args(args))
    summary = run_sweep(spec, args.out, engine, chunk_rows=args.chunk_rows, flush_s=args.flush_s,
                        progress=progress.enabled())
    print(summary.text())
    if summary.all_failed:
        from ..sweep.runner import AllRunsFailedError

        why, n = summary.error_reasons[0] if summary.error_reasons else ("(no reason recorded)", summary.runs_total)
        raise AllRunsFailedError(f"all {summary.runs_total} runs of the sweep failed; most common reason "
                                 f"({n} runs): {why}")
    return 0


def _rerun(directory: str, run_id: int, rerun, args) -> int:
    from ..sweep.engine import LocalProcessEngine
    from ._common import to_json_text

    workers = 1 if args.workers is None else args.workers
    stored, fresh, diff = rerun(directory, run_id, LocalProcessEngine(workers=workers))
    out = {
        "run_id": run_id,
        "identical": not diff,
        "differences": {k: {"stored": a, "recomputed": b} for k, (a, b) in diff.items()},
        "row": fresh,
    }
    print(to_json_text(out))
    if diff:
        print(f"isci: rerun of {run_id} differs from the stored row in {len(diff)} column(s)", file=sys.stderr)
        return 1
    return 0


def _report(args: argparse.Namespace) -> int:
    from ..sweep.report import sweep_report

    out = check_output_dir(Path(args.out) if args.out else Path(args.dir) / "report", "--out")
    rep = sweep_report(args.dir, out, plots=not args.no_plots)
    print(rep["text"])
    return 0
