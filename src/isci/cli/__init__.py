"""Command-line interface: thin shells over the library API.

Each sub-command lives in its own module exposing ``register(subparsers)``; the
module's handler returns an exit status. Errors derived from
:class:`isci.errors.IsciError` are printed as one line on stderr and mapped to their
exit code (2 bad input, 3 infeasible, 4 solver failure) without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import InputError, IsciError

COMMANDS = ["evaluate", "scenario", "locate", "reproduce", "fit_layout", "sweep", "serve", "replay"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line and exit status 2."""

    def error(self, message: str) -> None:  # pragma: no cover - exercised via CLI tests
        raise InputError("arguments", " ".join(sys.argv[1:]), message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="isci", description="Adaptive ISCI for indoor visible light systems")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as err:  # a command not built yet
            if err.name and err.name.endswith(f"cli.{name}"):
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.handler(args) or 0)
    except IsciError as err:
        print(f"isci: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("isci: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``isci ... | head``): stop quietly, like any Unix filter,
        # and keep Python from reporting the failed flush of stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
