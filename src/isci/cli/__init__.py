"""Command-line interface: thin shells over the library API.

Each sub-command lives in its own module exposing ``register(subparsers)``; the
module's handler returns an exit status. The exit statuses are the same for every command
(see :mod:`isci.errors` and ``docs/cli.md``): 0 ok, 1 internal error, 2 bad input,
3 infeasible, 4 solver failure, 5 I/O failure, 130 interrupted, 143 terminated (SIGTERM),
141 closed stdout. Errors are printed as one line on stderr (``isci: error: ...``)
without a traceback, unless ``--debug`` is given.

Adding a command: create ``isci/cli/<name>.py`` with ``register(sub)`` that calls
``sub.add_parser("<name>", help=...)`` and ``set_defaults(handler=run)``, and add ``"<name>"``
to :data:`COMMANDS`. The sub-parser gets the global options (``--debug``, ``--progress``,
``--no-progress``) and the help formatter that shows every default by itself; a command
reading a scenario uses ``_common.add_scenario_argument`` (``SCENARIO`` and ``--set``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import warnings

from .. import progress
from ..errors import InputError, IsciError, IsciIOError, Terminated, raise_terminated
from ._common import GLOBAL_OPTIONS, HelpFormatter, add_global_options, progress_mode

COMMANDS = ["evaluate", "scenario", "locate", "reproduce", "fit_layout", "sweep", "channel", "day", "faults", "serve", "replay"]

#: Exit status of an unexpected exception (a bug): one line, ``--debug`` for the traceback.
INTERNAL_ERROR = 1


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("isci")
    except metadata.PackageNotFoundError:  # a source tree on PYTHONPATH, not installed
        from .. import __version__

        return __version__


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line and exit status 2; every sub-command
    parser gets the global options and shows the defaults of its options in ``--help``."""

    def __init__(self, *args, _top: bool = False, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        if not _top:
            kwargs.setdefault("conflict_handler", "resolve")  # a command may redefine a global option
        super().__init__(*args, **kwargs)
        self._top = _top
        if not _top:
            add_global_options(self, top=False)

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", _Parser)
        return super().add_subparsers(**kwargs)

    def error(self, message: str) -> None:  # pragma: no cover - exercised via CLI tests
        raise UsageError(self.prog, " ".join(_ARGV), message)


class UsageError(InputError):
    """Bad command-line arguments (exit status 2): ``isci sweep: argument --engine: invalid choice ...``."""

    def __init__(self, prog: str, argv: str, message: str):
        super().__init__(prog, argv, message)
        self.args = (f"{prog}: {message} (see {prog} --help)",)


_ARGV: list[str] = []


class _VersionAction(argparse._VersionAction):
    """``--version``: the version is looked up only when asked for (``importlib.metadata``
    scans every installed distribution, ~7 ms of every command otherwise)."""

    def __call__(self, parser, namespace, values, option_string=None):
        self.version = f"isci {_version()}"
        super().__call__(parser, namespace, values, option_string)


def _command_parser(argv: list[str]) -> argparse.ArgumentParser | None:
    """A parser with only the command ``argv`` runs, when only global flags precede its name
    (``isci --debug reproduce ...``) and its module registers that name; else None (help, a bad
    or unknown name, ``sweep-report``: the full parser, with its messages)."""
    name = next((tok for tok in argv if tok not in GLOBAL_OPTIONS), None)
    mod = None if name is None else name.replace("-", "_")
    if mod not in COMMANDS:
        return None
    parser = build_parser(mod)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser if name in sub.choices else None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``isci`` parser with every command of :data:`COMMANDS`, or with the commands of the
    one module ``only`` (what :func:`main` uses to run a named command: importing and
    registering the other commands' modules is work no run needs)."""
    parser = _Parser(prog="isci", description="Adaptive ISCI for indoor visible light systems. "
                     "Exit status: 0 ok, 2 bad input, 3 infeasible, 4 solver failure, 5 I/O failure, "
                     "130 interrupted (see docs/cli.md).", _top=True)
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    add_global_options(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS if only is None else [only]:
        try:
            mod = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as err:  # a command not built yet
            if err.name and err.name.endswith(f"cli.{name}"):
                continue
            raise
        mod.register(sub)
    return parser


def iter_parsers(parser: argparse.ArgumentParser | None = None, prefix: str = "isci"):
    """``(command line prefix, parser)`` of every (sub-)command that runs something, depth first
    (``"isci sweep"``, ``"isci scenario show"``, ...); ``parser`` default: :func:`build_parser`."""
    parser = parser or build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                if any(isinstance(a, argparse._SubParsersAction) for a in sub._actions):
                    yield from iter_parsers(sub, f"{prefix} {name}")
                else:
                    yield f"{prefix} {name}", sub


def _option_cell(action: argparse.Action) -> str:
    names = ", ".join(action.option_strings) or (action.metavar or action.dest).upper()
    if action.option_strings and action.nargs != 0:
        mv = action.metavar or ("{" + ",".join(map(str, action.choices)) + "}" if action.choices else action.dest.upper())
        names += " " + (" ".join(mv) if isinstance(mv, tuple) else mv)
    return f"`{names}`"


def options_table(parser: argparse.ArgumentParser | None = None) -> str:
    """Markdown table of every command and every option with its help (defaults included) --
    the README's command table, generated from the parsers themselves."""
    rows = ["| command | option | meaning (default) |", "|---|---|---|"]
    for prog, sub in iter_parsers(parser):
        fmt = sub._get_formatter()
        first = True
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
                continue
            if action.option_strings and action.option_strings[0] in GLOBAL_OPTIONS:
                continue  # listed once, under `isci`
            text = fmt._expand_help(action) if action.help else ""
            rows.append(f"| {'`' + prog + '`' if first else ''} | {_option_cell(action)} | {' '.join(text.split())} |")
            first = False
    top = parser or build_parser()
    fmt = top._get_formatter()
    for action in top._actions:
        if action.option_strings and (action.option_strings[0] in GLOBAL_OPTIONS or action.dest == "version"):
            where = "`isci`" if action.dest == "version" else "`isci`, every command"
            rows.append(f"| {where} | {_option_cell(action)} | {' '.join(fmt._expand_help(action).split())} |")
    return "\n".join(rows)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``isci: warning: <message>`` for isci's own warnings (e.g. a partial scenario file);
    others as Python shows them."""
    if getattr(category, "__module__", "").split(".")[0] == "isci":
        print(f"isci: warning: {' '.join(str(message).split())}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _print_error(message: str, debug: bool) -> None:
    if debug:
        import traceback

        traceback.print_exc(file=sys.stderr)
    print(f"isci: {message}", file=sys.stderr)


_MALLOC_TUNED: list[bool] = []


def _tune_malloc() -> None:
    """Let glibc keep freed memory for reuse: blocks under 4 MB from the heap
    (``M_MMAP_THRESHOLD``), up to 32 MB of free heap kept (``M_TRIM_THRESHOLD``). Once per process.

    A command allocates and frees many NumPy temporaries of 0.1-3 MB; by default glibc hands
    each back to the kernel and the next one faults in fresh zeroed pages: ~28,000 page faults
    in ``isci reproduce --no-figures``, ~40 ms of system time (issue 13); with these settings
    ~16,000, peak RSS +1 MB. Arrays of 4 MB and more are still mapped and unmapped one by one, so
    large runs keep their peak. Not glibc (macOS, musl): nothing.
    """
    if _MALLOC_TUNED:
        return
    _MALLOC_TUNED.append(True)
    try:
        if not os.confstr("CS_GNU_LIBC_VERSION"):
            return
        import ctypes

        libc = ctypes.CDLL(None)
        libc.mallopt(-3, 4 << 20)  # M_MMAP_THRESHOLD (malloc.h)
        libc.mallopt(-1, 32 << 20)  # M_TRIM_THRESHOLD
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not glibc
        pass


def main(argv: list[str] | None = None) -> int:
    """Run one ``isci`` command; return its exit status (never raises, except ``SystemExit``
    from ``--help`` / ``--version`` being turned into their status)."""
    _tune_malloc()
    argv = list(sys.argv[1:] if argv is None else argv)
    _ARGV[:] = argv
    debug = "--debug" in argv[: argv.index("--")] if "--" in argv else "--debug" in argv
    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, raise_terminated)  # clean up (flush, stop workers), exit 143
    old_progress = progress.mode()
    try:
        parser = _command_parser(argv) or build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as ex:  # --help, --version
            return int(ex.code or 0) if not isinstance(ex.code, str) else 2
        if getattr(args, "handler", None) is None:  # plain `isci` (or only global options): the help, status 0
            parser.print_help(sys.stdout)
            return 0
        progress.configure(progress_mode(args))
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning  # isci's warnings as one line each; restored on exit
            return int(args.handler(args) or 0)
    except IsciError as err:
        _print_error(f"error: {err}", debug)
        return err.exit_code
    except Terminated:
        _print_error("terminated", debug)
        return Terminated.exit_code
    except KeyboardInterrupt:
        _print_error("interrupted", debug)
        return 130
    except BrokenPipeError:
        # the reader went away (``isci ... | head``): stop quietly, like any Unix filter,
        # and keep Python from reporting the failed flush of stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as err:  # an I/O failure nobody wrapped: still one line naming the path
        e = IsciIOError.from_os_error(err, action="I/O error on")
        _print_error(f"error: {e}", debug)
        return e.exit_code
    except MemoryError:
        _print_error("error: out of memory (reduce the grid, table or batch sizes; see docs/cli.md)", debug)
        return IsciIOError.exit_code
    except Exception as err:  # a bug: one line, the traceback with --debug
        text = " ".join(str(err).split())[:300]
        _print_error(f"internal error: {type(err).__name__}: {text} (rerun with --debug for the traceback)", debug)
        return INTERNAL_ERROR
    finally:
        progress.configure(old_progress)
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
