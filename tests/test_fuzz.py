"""Fuzzing the CLI with scenario documents drawn from the schema and with argument lists.

Hypothesis starts from a small variant of the paper scenario (coarse grid, coarse floor
elements, coarse body patches) and mutates it: valid values near the current one, boundary
values (0, tiny, huge, inf, nan, negative), wrong types (booleans, strings, arrays, tables),
missing keys and sections, unknown keys and sections, a ``base``. Each document is written to
a TOML file and run in-process through ``isci.cli.main`` for ``scenario validate``,
``evaluate`` and ``locate`` (a few positions). What must hold for every document:

- the exit status is 0, 2 (bad input) or 3 (infeasible);
- on 2, stderr is exactly one line starting with ``isci: error:`` and no ``--json`` file exists;
- on 3, stderr holds only ``isci: ...`` lines (no traceback);
- nothing else escapes ``main`` (an exception or an isci RuntimeWarning fails the test).

``ISCI_MEMORY_LIMIT`` is set to 256 MiB so that a mutation towards a huge grid or table is
refused by the resource guard instead of slowing the run; examples are bounded so the file
runs in well under a minute.
"""

from __future__ import annotations

import collections
import math
import os
import tempfile
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from isci.cli import main
from isci.resources import ENV_VAR
from isci.scenario import Scenario, paper_dict

SMALL = {
    "receiver": {"grid_spacing_m": 0.25},
    "sensing": {"floor_element_m": 0.5},
    "user": {"patch_m": 0.25},
    "trajectory": {"dwell_s": 5.0, "wander_s": 5.0, "wander_back_s": 5.0},
}


def _small_paper() -> dict:
    d = paper_dict()
    for sec, vals in SMALL.items():
        d.setdefault(sec, {}).update(vals)
    return d


def _schema_fields() -> list[tuple[str, str]]:
    out = [("", name) for name, f in Scenario.model_fields.items()
           if not (isinstance(f.annotation, type) and hasattr(f.annotation, "model_fields"))]
    for sec, f in Scenario.model_fields.items():
        ann = f.annotation
        if isinstance(ann, type) and hasattr(ann, "model_fields"):
            out += [(sec, name) for name in ann.model_fields]
    return out


FIELDS = _schema_fields()
SECTIONS = sorted({s for s, _ in FIELDS if s})

BOUNDARY = [0, 0.0, -1.0, 1e-300, 1e-9, 1.0, 1e9, 1e308, math.inf, -math.inf, math.nan, 2**63, -(2**63)]
WRONG_TYPES = [True, False, "1.5", "", "weighted", [1.0, 2.0], [], {"x": 1}, [[1.0, 1.0], [2.0, 2.0]]]


def _near(value):
    """Valid-looking values near a numeric field's current value."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return st.nothing()
    if isinstance(value, int):
        return st.sampled_from([value, value + 1, max(value - 1, 0), 2 * value])
    return st.sampled_from([value, value * 0.5, value * 2.0, value * 1.1, value + 1e-6])


@st.composite
def mutation(draw, doc):
    kind = draw(st.sampled_from(["set", "set", "set", "delete_key", "delete_section", "extra_key",
                                 "extra_section", "base"]))
    if kind in ("set", "delete_key"):
        sec, name = draw(st.sampled_from(FIELDS))
        node = doc if not sec else doc.setdefault(sec, {})
        if not isinstance(node, dict):
            return
        if kind == "delete_key":
            node.pop(name, None)
            return
        current = node.get(name)
        value = draw(st.one_of(_near(current), st.sampled_from(BOUNDARY), st.sampled_from(WRONG_TYPES),
                               st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10**6),
                               st.text(max_size=8)))
        node[name] = value
    elif kind == "delete_section":
        doc.pop(draw(st.sampled_from(SECTIONS)), None)
    elif kind == "extra_key":
        sec = draw(st.sampled_from(SECTIONS))
        if isinstance(doc.get(sec), dict):
            doc[sec][draw(st.sampled_from(["colour", "length", "p_max", "x"]))] = 1
    elif kind == "extra_section":
        doc[draw(st.sampled_from(["lighting", "roomz", "faults_x"]))] = {"a": 1}
    else:
        doc["base"] = draw(st.sampled_from(["paper", "none", "komine", 3, True]))


@st.composite
def documents(draw):
    start = draw(st.sampled_from(["full", "base"]))
    doc = _small_paper() if start == "full" else {"base": "paper", **{k: dict(v) for k, v in SMALL.items()}}
    if draw(st.booleans()) and isinstance(doc.get("leds"), dict):  # a random layout of a few LEDs
        doc["leds"].update(layout="random", count=draw(st.integers(1, 12)), seed=draw(st.integers(0, 99)))
        doc["leds"].pop("positions_m", None)
    for _ in range(draw(st.integers(0, 4))):
        draw(mutation(doc))
    return doc


def _write(doc: dict, folder: Path) -> Path:
    f = folder / "fuzz.toml"
    try:
        f.write_text(tomli_w.dumps(doc))
    except (TypeError, ValueError):  # e.g. an integer beyond TOML's 64 bits: write it as text
        f.write_text(tomli_w.dumps({k: v for k, v in doc.items() if not isinstance(v, dict)})
                     + "\n" + "\n".join(f"[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
                                        for k, v in doc.items() if isinstance(v, dict)))
    return f


def _toml_value(v) -> str:
    try:
        return tomli_w.dumps({"v": v})[4:].strip()
    except (TypeError, ValueError):
        return f'"{v}"'


def _check(rc: int, err: str, out_file: Path | None) -> None:
    SEEN[rc] += 1
    assert rc in (0, 2, 3), (rc, err)
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if rc == 2:
        assert len(lines) == 1, err
        assert lines[0].startswith("isci: error:"), err
        if out_file is not None:
            assert not out_file.exists(), "output written although the input was refused"
    elif rc == 3:
        assert lines and all(ln.startswith("isci: ") for ln in lines), err


#: examples per test; ISCI_FUZZ_EXAMPLES=2000 for a long hunt
EXAMPLES = int(os.environ.get("ISCI_FUZZ_EXAMPLES", "100"))
#: exit statuses seen (printed with -s; a hunt shows whether the mutations reach every class)
SEEN: collections.Counter = collections.Counter()

SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=False,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.data_too_large])


@pytest.fixture(autouse=True)
def _small_memory_limit(monkeypatch):
    monkeypatch.setenv(ENV_VAR, "256MiB")
    yield
    if os.environ.get("ISCI_FUZZ_EXAMPLES"):
        print("exit statuses:", dict(SEEN))


pytestmark = pytest.mark.filterwarnings("ignore::isci.scenario.PartialScenarioWarning")


@given(doc=documents(), command=st.sampled_from(["validate", "evaluate", "locate"]),
       positions=st.sampled_from(["1", "3", "8"]))
@SETTINGS
def test_fuzzed_scenarios_exit_cleanly(capsys, doc, command, positions):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        f = _write(doc, folder)
        out = folder / "out" / "r.json"
        if command == "validate":
            argv, out = ["scenario", "validate", str(f)], None
        elif command == "evaluate":
            argv = ["evaluate", str(f), "--json", str(out)]
        else:
            argv = ["locate", str(f), "--positions", positions, "--json", str(out)]
        capsys.readouterr()
        rc = main(argv)
        _, err = capsys.readouterr()
        _check(rc, err, out)


ARG_WORDS = ["evaluate", "locate", "scenario", "validate", "show", "--resolved", "--json", "--positions",
             "--seed", "--only-receiving", "--help-me", "-x", "0", "1", "-1", "2", "abc", "1e3", "nan", "",
             "{scenario}", "{missing}", "{folder}", "{out}", "/dev/null",
             # --set NAME=VALUE (any command): valid, out of range, wrong type, unknown, malformed
             "--set", "receiver.grid_spacing_m=0.3", "modes.snr_threshold_db=inf", "leds.p_max_w=true",
             "nosuch.field=1", "room.length_m=", "=1", "sensing.refine='weighted'", "leds.count=[1,2]"]


@given(words=st.lists(st.sampled_from(ARG_WORDS), min_size=0, max_size=6),
       command=st.sampled_from([["evaluate"], ["locate"], ["scenario", "validate"], ["scenario", "show"], []]))
@SETTINGS
def test_fuzzed_argument_lists_exit_cleanly(capsys, words, command):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sc = _write(_small_paper(), folder)
        out = folder / "o" / "r.json"
        subst = {"{scenario}": str(sc), "{missing}": str(folder / "missing.toml"), "{folder}": str(folder),
                 "{out}": str(out)}
        argv = command + [subst.get(w, w) for w in words]
        if "--positions" in argv:  # keep any accepted batch small
            i = argv.index("--positions")
            if i + 1 < len(argv) and argv[i + 1].isdigit() and int(argv[i + 1]) > 50:
                argv[i + 1] = "5"
        if argv[:1] == ["locate"] and "--positions" not in argv:
            argv += ["--positions", "3"]
        capsys.readouterr()
        cwd = os.getcwd()
        os.chdir(folder)  # a relative output path (``--json 0``) lands in the temporary folder
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse's --help / usage paths
            rc = int(exc.code or 0)
        finally:
            os.chdir(cwd)
        _, err = capsys.readouterr()
        _check(rc, err, out if "--json" in argv else None)
