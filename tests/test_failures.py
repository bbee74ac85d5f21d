"""Failure semantics of every command (issue 9, item 3): exit statuses, one stderr line without
a traceback, nothing partial written, atomic 0644 outputs, sweep robustness and processes.

Each test asserts the exit status, a single stderr line naming the path or field and the rule,
no traceback and no output. Full-disk cases monkeypatch the write to raise ``OSError(ENOSPC)``
part-way through.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from isci.cli import main
from isci.errors import IsciIOError
from isci.io import atomic_write, file_mode, save_figure, write_json
from isci.sweep import comparable, read_rows
from isci.sweep.storage import chunk_files

SRC = str(Path(__file__).resolve().parents[1] / "src")
# small, fast versions of the paper pipeline
COARSE = ["--set", "receiver.grid_spacing_m=0.25", "--set", "sensing.floor_element_m=0.5", "--set", "user.patch_m=0.25",
          "--set", "trajectory.dt_s=1.0"]
STAND_IN = ["sweep", "--pipeline", "stand-in", "--param", "leds.wall_margin_m=0.25", "--workers", "1", "--no-progress"]


def one_line(err: str, *words: str) -> str:
    """The single stderr line, after checking it is one line, has no traceback, names ``words``."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("isci: ") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def run(capsys, *argv) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def leftovers(folder: Path) -> list[str]:
    """Temporary or partial files anywhere below ``folder``."""
    return [str(p) for p in folder.rglob("*") if p.name.startswith(".tmp-")]


def enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# ---------------------------------------------------------------------- exit-status table
def test_exit_status_table_and_debug(capsys, monkeypatch):
    from isci.cli import evaluate

    def boom(args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(evaluate, "run", boom)
    code, _, err = run(capsys, "evaluate")
    assert code == 1
    one_line(err, "internal error", "ZeroDivisionError", "--debug")
    code, _, err = run(capsys, "evaluate", "--debug")  # the traceback, then the same line
    assert code == 1 and "Traceback" in err and err.strip().splitlines()[-1].startswith("isci: internal error")

    def disk_full(args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/some/where.json")

    monkeypatch.setattr(evaluate, "run", disk_full)
    code, _, err = run(capsys, "evaluate")
    assert code == 5
    one_line(err, "/some/where.json", "No space left on device")
    code, _, err = run(capsys, "--debug", "evaluate")  # a global option before the command works too
    assert code == 5 and "Traceback" in err

    def no_memory(args):
        raise MemoryError

    monkeypatch.setattr(evaluate, "run", no_memory)
    code, _, err = run(capsys, "evaluate")
    assert code == 5
    one_line(err, "out of memory")

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate, "run", interrupted)
    code, _, err = run(capsys, "evaluate")
    assert code == 130 and one_line(err) == "isci: interrupted"


def test_io_error_names_the_path_and_exits_5():
    e = IsciIOError.from_os_error(OSError(errno.EACCES, "Permission denied"), "/x/y.json")
    assert e.exit_code == 5 and str(e) == "cannot write /x/y.json: Permission denied [errno 13]"


# ---------------------------------------------------------------------- bad output paths, up front
@pytest.mark.parametrize("argv, field", [
    (["evaluate", "--json", "{f}/x.json"], "--json"),
    (["locate", "--positions", "5", "--json", "{f}/x.json"], "--json"),
    (["reproduce", "--no-figures", "--out", "{f}/o"], "--out"),
    (["reproduce", "--no-figures", "--out", "{f}"], "--out"),
    (["reproduce", "--no-figures", "--out", "{t}/o", "--json", "{f}/r.json"], "--json"),
    (["fit-layout", "--count", "0", "--calibrate-eta", "--json", "{f}/x.json"], "--json"),
    (["sweep", "--layouts", "2", "--pipeline", "stand-in", "--out", "{f}/s"], "--out"),
    (["sweep", "--layouts", "2", "--pipeline", "stand-in", "--out", "{f}"], "--out"),
    (["sweep-report", "{t}", "--out", "{f}/rep"], "--out"),
])
def test_file_where_a_folder_is_expected_exits_2_before_work(argv, field, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("I am a file\n")
    argv = [a.format(f=afile, t=tmp_path) for a in argv]
    code, out, err = run(capsys, *argv)
    assert code == 2
    one_line(err, field, str(afile))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"] and afile.read_text() == "I am a file\n"


def _as_nobody() -> dict | None:
    """subprocess keyword arguments that run a command as an unprivileged user (root ignores
    permissions), or None when that is impossible here."""
    if os.geteuid() != 0:
        return {}
    try:
        import pwd

        pwd.getpwnam("nobody")
    except (KeyError, ImportError):
        return None
    return {"user": "nobody", "group": "nogroup" if _has_group("nogroup") else None}


def _has_group(name: str) -> bool:
    import grp

    try:
        grp.getgrnam(name)
        return True
    except KeyError:
        return False


def _run_as_nobody(argv: list[str], base: Path) -> subprocess.CompletedProcess | None:
    """Run ``isci argv`` as an unprivileged user (root ignores folder permissions); None when
    impossible here (no such user, or the interpreter is not readable by it)."""
    kw: dict = {}
    if os.geteuid() == 0:
        try:
            import pwd

            pwd.getpwnam("nobody")
        except (KeyError, ImportError):
            return None
        kw["user"] = "nobody"
    env = dict(os.environ, PYTHONPATH=SRC, HOME=str(base))
    try:
        r = subprocess.run([sys.executable, "-m", "isci", *argv], capture_output=True, text=True, env=env, cwd=base,
                           timeout=120, **kw)
    except PermissionError:
        return None
    if "isci:" not in r.stderr and r.returncode != 0:  # the interpreter or the sources are unreadable
        return None
    return r


def test_read_only_sweep_folder_is_refused_with_one_line(tmp_path, capsys, monkeypatch):
    import shutil
    import tempfile

    base = Path(tempfile.mkdtemp(prefix="isci-ro-"))
    try:
        os.chmod(base, 0o755)
        ro = base / "ro"
        ro.mkdir()
        os.chmod(ro, 0o555)
        real = [_run_as_nobody([*STAND_IN, "--layouts", "2", "--out", str(out)], base) for out in (ro, ro / "sub")]
        for r in real:
            if r is not None:
                assert r.returncode == 2, r.stderr
                one_line(r.stderr, str(ro), "not writable")
                assert list(ro.iterdir()) == []
    finally:
        os.chmod(base / "ro", 0o755)
        shutil.rmtree(base, ignore_errors=True)
    if real[0] is not None:
        return
    # as root without a usable unprivileged user: the same two checks with the kernel's answers faked
    import isci.cli._common as common
    import isci.sweep.storage as storage

    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access
    monkeypatch.setattr(common.os, "access", lambda p, m: False if Path(p) == ro else real_access(p, m))
    for out in (ro, ro / "sub"):
        code, _, err = run(capsys, *STAND_IN, "--layouts", "2", "--out", out)
        assert code == 2
        one_line(err, str(ro), "not writable")
    monkeypatch.undo()
    # not detected up front (e.g. a read-only mount): the first write fails -> exit 5 naming the path
    real_open = os.open

    def denied(path, *a, **k):
        if Path(path).parent == ro:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(storage.os, "open", denied)
    code, _, err = run(capsys, *STAND_IN, "--layouts", "2", "--out", ro)
    assert code == 5
    one_line(err, str(ro), "Permission denied")
    assert list(ro.iterdir()) == []


# ---------------------------------------------------------------------- atomic writes, modes, full disk
@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_get_the_mode_of_an_ordinary_file(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        assert file_mode() == mode
        j = write_json(tmp_path / "a.json", {"v": 1})
        from isci.sweep.storage import write_chunk

        c = write_chunk(tmp_path, [{"run_id": 0, "status": "ok"}])
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt

        fig = plt.figure()
        png = save_figure(fig, tmp_path / "f.png")
        plt.close(fig)
    finally:
        os.umask(old)
    for p in (j, c, png):
        assert (p.stat().st_mode & 0o777) == mode, p
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_command_outputs_are_readable_by_others(tmp_path, capsys):
    # issue 9: every JSON output was 0600 (mkstemp's mode survived the rename)
    old = os.umask(0o022)
    try:
        out = tmp_path / "ev.json"
        code, _, _ = run(capsys, "evaluate", *COARSE, "--json", out)
        s = tmp_path / "s"
        assert run(capsys, *STAND_IN, "--layouts", "2", "--out", s)[0] == 0
    finally:
        os.umask(old)
    assert code in (0, 3)
    files = [out, s / "sweep.json", s / "summary.json", *chunk_files(s)]
    assert {f.name: f.stat().st_mode & 0o777 for f in files} == {f.name: 0o644 for f in files}


def test_atomic_write_failure_leaves_the_old_file_and_no_temporary(tmp_path):
    f = tmp_path / "r.txt"
    f.write_text("old")
    with pytest.raises(IsciIOError, match="r.txt"):
        with atomic_write(f) as fh:
            fh.write("half of the new")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert f.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["r.txt"]


def test_full_disk_on_json_exits_5_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    import isci.io

    out = tmp_path / "sub" / "ev.json"
    monkeypatch.setattr(isci.io.os, "fsync", enospc)  # the data does not reach the disk
    code, _, err = run(capsys, "evaluate", *COARSE, "--json", out)
    assert code == 5
    one_line(err, str(out), "No space left on device")
    assert not out.exists() and not leftovers(tmp_path)


def test_full_disk_on_a_png_leaves_no_partial_figure(tmp_path, capsys, monkeypatch):
    import matplotlib.figure

    def half_png(self, fname, *args, **kwargs):
        fname.write(b"\x89PNG\r\n\x1a\n partial")  # the first bytes made it, then the disk is full
        enospc()

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", half_png)
    out = tmp_path / "o"
    code, _, err = run(capsys, "reproduce", *COARSE, "--out", out)
    assert code == 5
    one_line(err, str(out / "fig2a.png"), "No space left on device")
    assert not list(out.glob("*.png")) and not leftovers(tmp_path)
    assert not (out / "report.json").exists()  # the run stopped at its first failed write


def test_full_disk_on_a_parquet_chunk_leaves_nothing(tmp_path, capsys, monkeypatch):
    import isci.sweep.storage as storage

    def half_chunk(table, where, **kw):
        where.write(b"PAR1 partial")
        enospc()

    monkeypatch.setattr(storage.pq, "write_table", half_chunk)
    d = tmp_path / "s"
    code, _, err = run(capsys, *STAND_IN, "--layouts", "2", "--out", d)
    assert code == 5
    one_line(err, str(d / "chunks"), ".parquet", "No space left on device")
    # nothing half-written and, since no row was stored, no sweep.json or .lock either
    assert not leftovers(tmp_path) and not d.exists()


# ---------------------------------------------------------------------- infeasible reproduce
def test_reproduce_exits_3_on_an_infeasible_mode_after_writing(tmp_path, capsys):
    out = tmp_path / "o"
    js = tmp_path / "r.json"
    code, stdout, err = run(capsys, "reproduce", *COARSE, "--set", "modes.e_min_e=1900", "--no-figures",
                            "--out", out, "--json", js)
    assert code == 3
    assert (out / "report.json").is_file() and js.is_file()  # written first
    line = [ln for ln in err.strip().splitlines() if ln.startswith("isci: infeasible")]
    assert len(line) == 1 and "enhanced" in line[0] and "Traceback" not in err
    assert json.loads(js.read_text())["modes"]["enhanced"]["status"] != "optimal"
    code_eval, _, _ = run(capsys, "evaluate", *COARSE, "--set", "modes.e_min_e=1900")
    assert code_eval == 3  # the same status as evaluate


# ---------------------------------------------------------------------- sweeps
def test_truncated_chunk_is_quarantined_and_resume_gives_the_exact_rows(tmp_path, capsys):
    cmd = [*STAND_IN, "--layouts", "8", "--seed", "5", "--chunk-rows", "2"]
    ref, d = tmp_path / "ref", tmp_path / "d"
    assert run(capsys, *cmd, "--out", ref)[0] == 0
    assert run(capsys, *cmd, "--out", d)[0] == 0
    chunks = chunk_files(d)
    assert len(chunks) == 4
    victim = chunks[1]
    victim_ids = pq.read_table(victim, columns=["run_id"]).column("run_id").to_pylist()
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])  # a truncated copy

    # readers do not crash: the report skips the chunk (one warning), --rerun works on the others
    code, _, err = run(capsys, "sweep-report", d, "--no-plots")
    assert code == 0
    one_line(err, "warning", victim.name, "corrupt")
    other = next(i for i in range(8) if i not in victim_ids)
    assert run(capsys, "sweep", "--rerun", d, other)[0] == 0
    code, _, err = run(capsys, "sweep", "--rerun", d, victim_ids[0])
    assert code == 2 and "not stored" in err.strip().splitlines()[-1]

    # the next sweep quarantines it (one line) and computes its runs again
    code, out, err = run(capsys, *cmd, "--out", d)
    assert code == 0, err
    one_line(err, "warning", victim.name, "recomputed")
    assert f"8 runs stored (6 before, 2 new" in out
    assert not victim.exists() and victim.with_name(victim.name + ".corrupt").is_file()
    assert comparable(read_rows(d)).equals(comparable(read_rows(ref)))


def test_sweep_whose_runs_all_fail_exits_4_with_the_reason(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ISCI_SWEEP_STANDIN_FAIL", "lamp database offline")
    d = tmp_path / "s"
    code, out, err = run(capsys, *STAND_IN, "--layouts", "3", "--out", d)
    assert code == 4
    one_line(err, "all 3 runs", "failed", "lamp database offline")
    assert "most common error (3 of 3 failed runs)" in out
    assert read_rows(d).num_rows == 3  # the failed rows are kept


def test_sweep_with_failing_runs_prints_the_reason(tmp_path, capsys):
    # issue 9: `--param leds.count=1` used to exit 0 printing only "status: error 2"
    d = tmp_path / "s"
    code, out, err = run(capsys, "sweep", "--layouts", "2", "--workers", "1", "--no-progress",
                         "--param", "leds.count=1", "--out", d)
    assert code in (2, 4)  # rejected up front by the scenario validation, or every run fails
    line = one_line(err)
    assert "leds" in line and ("3 LEDs" in line or "leds.count" in line)
    if code == 2:
        assert not d.exists()


@pytest.mark.parametrize("address", ["not an address", "tcp://", "tcp://host:99999", "http://x:1"])
def test_malformed_scheduler_address_exits_2(tmp_path, capsys, address):
    d = tmp_path / "s"
    code, _, err = run(capsys, "sweep", "--layouts", "2", "--scheduler", address, "--out", d)
    assert code == 2
    one_line(err, "--scheduler", "must be an address")
    assert not d.exists()


def test_unreachable_scheduler_waits_a_bounded_time_exits_5_leaves_nothing(tmp_path, capsys):
    d = tmp_path / "s"
    code, _, err = run(capsys, *[a for a in STAND_IN if a not in ("--workers", "1")], "--layouts", "2",
                       "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1", "--out", d)
    assert code == 5
    one_line(err, "tcp://127.0.0.1:9", "cannot connect", "1 s")
    assert not d.exists()  # no .lock, no sweep.json
    # an existing folder is left as it was
    d.mkdir()
    code, _, err = run(capsys, *[a for a in STAND_IN if a not in ("--workers", "1")], "--layouts", "2",
                       "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1", "--out", d)
    assert code == 5 and list(d.iterdir()) == []


@pytest.fixture(scope="module")
def stored_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("stored")
    assert main([*STAND_IN, "--layouts", "3", "--out", str(d)]) == 0
    return d


@pytest.mark.parametrize("text, rule", [
    ("{not json", "malformed JSON"),
    ("[1, 2]", "expected a JSON object"),
    ('{"version": 1}', "missing key"),
    ("VERSION", "missing key"),  # the stored spec without one key
    ("LAYOUTS", "malformed sweep spec"),  # a wrong type
    ("\xff\xfe binary", "malformed JSON"),
])
def test_malformed_sweep_json_exits_2_one_line(tmp_path, capsys, stored_sweep, text, rule):
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(stored_sweep, d)
    spec = json.loads((d / "sweep.json").read_text())
    if text == "VERSION":
        del spec["scenario"]
        text = json.dumps(spec)
    elif text == "LAYOUTS":
        spec["layouts"] = "many"
        text = json.dumps(spec)
    (d / "sweep.json").write_bytes(text.encode("latin-1"))
    for argv in (["sweep-report", d, "--no-plots"], ["sweep", "--rerun", d, "0"]):
        code, _, err = run(capsys, *argv)
        assert code == 2, argv
        one_line(err, "sweep.json", rule)
    assert not (d / "report").exists()


# ---------------------------------------------------------------------- workers die with the sweep
def _proc_stat(pid: int) -> tuple[str, int, str] | None:
    """(state, parent pid, start time) of a process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    rest = text[text.rindex(")") + 2:].split()
    return rest[0], int(rest[1]), rest[19]


def _descendants(root: int) -> dict[int, str]:
    """pid -> start time of every living descendant of ``root`` (scan of /proc)."""
    parent: dict[int, tuple[int, str]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _proc_stat(int(name))
            if st is not None and st[0] not in ("Z", "X"):
                parent[int(name)] = (st[1], st[2])
    out, frontier = {}, [root]
    while frontier:
        p = frontier.pop()
        for c, (pp, start) in parent.items():
            if pp == p and c not in out:
                out[c] = start
                frontier.append(c)
    return out


def _alive(pid: int, start: str) -> bool:
    st = _proc_stat(pid)
    return st is not None and st[2] == start and st[0] not in ("Z", "X")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig, engine", [(signal.SIGKILL, "process"), (signal.SIGTERM, "process"),
                                         (signal.SIGKILL, "dask"), (signal.SIGTERM, "dask")],
                         ids=["SIGKILL", "SIGTERM", "SIGKILL-dask", "SIGTERM-dask"])
def test_killing_the_sweep_leaves_no_process_behind(tmp_path, sig, engine):
    out = tmp_path / "s"
    env = dict(os.environ, PYTHONPATH=SRC, ISCI_SWEEP_STANDIN_GATE=str(tmp_path / "never"), ISCI_SWEEP_STANDIN_FREE="")
    env.pop("ISCI_SWEEP_STANDIN_FAIL", None)
    proc = subprocess.Popen([sys.executable, "-m", "isci", "sweep", "--layouts", "6", "--pipeline", "stand-in",
                             "--engine", engine, "--param", "leds.wall_margin_m=0.25", "--workers", "2", "--no-progress",
                             "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    desc: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 120  # guards against a hang only; nothing is timed
        while True:
            desc = _descendants(proc.pid)
            workers = [p for p in desc if "spawn_main" in _cmdline(p)]
            if len(workers) >= 2:
                break
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the sweep did not start its workers"
            time.sleep(0.05)
        desc = _descendants(proc.pid)  # workers and the multiprocessing resource tracker
        proc.send_signal(sig)  # the main process only, not its process group
        try:
            stdout, stderr = proc.communicate(timeout=60)  # EOF: nobody holds our pipes any more
        except subprocess.TimeoutExpired:
            pytest.fail(f"the pipes stay open: survivors {[_cmdline(p) for p, s in desc.items() if _alive(p, s)]}")
        deadline = time.monotonic() + 60
        while [p for p, start in desc.items() if _alive(p, start)]:
            assert time.monotonic() < deadline, f"survivors: {[_cmdline(p) for p, s in desc.items() if _alive(p, s)]}"
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p, start in desc.items():  # a failed test must not leave its survivors running
            if _alive(p, start):
                os.kill(p, signal.SIGKILL)
    if sig == signal.SIGTERM:
        assert proc.returncode == 143
        one_line(stderr, "terminated")
    else:
        assert proc.returncode == -signal.SIGKILL


# ---------------------------------------------------------------------- fit-layout messages
def test_fit_layout_blames_leds(capsys):
    code, _, err = run(capsys, "fit-layout", "--leds", "2", "--count", "3")
    assert code == 2
    one_line(err, "--leds", ">= 3")
    assert "--count" not in err


def test_fit_layout_unreachable_calibration_target(capsys):
    code, _, err = run(capsys, "fit-layout", "--count", "0", "--calibrate-eta", "1e9")
    assert code == 2
    line = one_line(err, "--calibrate-eta", "target unreachable")
    assert "[80, 640] W" in line  # 8 LEDs x p_min_w 10 W .. 8 x p_max_w 80 W
    assert "inconsisten" not in line and "minimum-violation" not in line


@pytest.mark.parametrize("content", [b"", b"PAR1", b"not parquet at all" * 10], ids=["empty", "magic-only", "garbage"])
def test_unreadable_chunks_are_quarantined_not_read(tmp_path, content, capsys):
    from isci.sweep.storage import quarantine_corrupt_chunks, stored_run_ids, write_chunk

    good = write_chunk(tmp_path, [{"run_id": 0, "status": "ok"}, {"run_id": 1, "status": "ok"}])
    bad = tmp_path / "chunks" / "chunk-000000002-feedface.parquet"
    bad.write_bytes(content)
    assert stored_run_ids(tmp_path) == {0, 1}  # a reader skips it, with one warning line
    one_line(capsys.readouterr().err, "warning", bad.name)
    moved = quarantine_corrupt_chunks(tmp_path)
    assert [(a.name, b.name) for a, b, _ in moved] == [(bad.name, bad.name + ".corrupt")]
    assert chunk_files(tmp_path) == [good] and read_rows(tmp_path).num_rows == 2
    # a chunk without a usable run_id column is no chunk either
    pq.write_table(__import__("pyarrow").table({"status": ["ok"]}), bad)
    assert [a.name for a, _, _ in quarantine_corrupt_chunks(tmp_path)] == [bad.name]
