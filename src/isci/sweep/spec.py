"""Sweep specification: base scenario, parameter grid, number of layouts, sweep seed.

A sweep is the Cartesian product of the values given with ``--param NAME=V1,V2,...``
(``NAME`` is any dotted scenario field, e.g. ``sensing.floor_element_m``) times ``N``
random LED layouts. Every run is identified by one integer ``run_id``::

    run_id = layout_index * n_combos + combo_index

so the runs of layout ``k`` for all parameter combinations are adjacent, and growing
``--layouts`` on an existing sweep keeps every stored ``run_id`` valid. The spec is
saved as ``sweep.json`` beside the data; a restart with the same command compares the
spec and skips the stored runs.
"""

from __future__ import annotations

import inspect
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..scenario import Scenario, default_scenario, load_scenario, scenario_from_dict

#: Names of the run functions of :data:`isci.sweep.pipeline.PIPELINES`. The spec only needs
#: the names (to validate ``--pipeline``), so it does not import the pipelines, which import it.
PIPELINE_NAMES = ("paper", "stand-in", "office-day")

__all__ = [
    "PIPELINE_NAMES",
    "SweepSpec",
    "RunTask",
    "parse_param",
    "parse_value",
    "RESERVED_FIELDS",
    "SPEC_FILE",
    "SPEC_VERSION",
]

SPEC_FILE = "sweep.json"
SPEC_VERSION = 1

#: Fields the sweep sets itself for every run (layout and randomness); not sweepable.
RESERVED_FIELDS = ("leds.layout", "leds.seed", "seed", "leds.positions_m")


def parse_value(text: str) -> Any:
    """One ``--param`` value: JSON literal if it parses (number, bool, list), else a string.

    ``"0.2"`` -> 0.2, ``"8"`` -> 8, ``"true"`` -> True, ``"[0.1, 0]"`` -> [0.1, 0],
    ``"full"`` -> ``"full"``. Non-finite numbers are rejected.
    """
    s = text.strip()
    if not s:
        raise InputError("--param", text, "empty value")
    try:
        v = json.loads(s)
    except json.JSONDecodeError:
        low = s.lower()
        if low in ("nan", "inf", "-inf", "infinity", "-infinity"):
            raise InputError("--param", text, "values must be finite") from None
        return s
    if isinstance(v, float) and not math.isfinite(v):
        raise InputError("--param", text, "values must be finite")
    if v is None or isinstance(v, dict):
        raise InputError("--param", text, "value must be a number, bool, string or list")
    return v


def _split_top_level(text: str) -> list[str]:
    """Split on commas that are not inside ``[...]`` (so list values can be given)."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
            if depth < 0:
                raise InputError("--param", text, "unbalanced ']'")
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    if depth != 0:
        raise InputError("--param", text, "unbalanced '['")
    parts.append("".join(cur))
    return parts


def parse_param(text: str) -> tuple[str, list[Any]]:
    """Parse ``NAME=V1,V2,...`` into ``(name, [values])``; values keep their order."""
    if "=" not in text:
        raise InputError("--param", text, "expected NAME=V1,V2,... (dotted scenario field)")
    name, _, rest = text.partition("=")
    name = name.strip()
    if not name or any(not p.isidentifier() for p in name.split(".")):
        raise InputError("--param", text, "NAME must be a dotted scenario field such as sensing.floor_element_m")
    if name in RESERVED_FIELDS:
        raise InputError("--param", text, f"{name} is set per run by the sweep (layout and seeds)")
    values = [parse_value(v) for v in _split_top_level(rest)]
    numeric = [isinstance(v, (int, float)) and not isinstance(v, bool) for v in values]
    if all(numeric) and any(isinstance(v, float) for v in values):
        values = [float(v) for v in values]  # one Parquet type per parameter column
    elif len({type(v) for v in values}) > 1:
        raise InputError("--param", text, "all values of a parameter must have one type")
    if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
        raise InputError("--param", text, "duplicate values")
    return name, values


def office_scenario() -> Scenario:
    """The embedded copy of ``examples/office.toml`` (``isci/data/office.toml``)."""
    import tomllib
    from importlib import resources

    return scenario_from_dict(tomllib.loads(resources.files("isci").joinpath("data", "office.toml").read_text()))


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep: its id, indices and the scenario overrides of its combination."""

    run_id: int
    combo_index: int
    layout_index: int
    params: dict[str, Any]


@dataclass
class SweepSpec:
    """Everything that determines the rows of a sweep (not how it is executed).

    Parameters
    ----------
    scenario : dict
        Base scenario as a plain nested dict (``Scenario.to_dict()``), stored in full so a
        sweep directory is self-contained.
    layouts : int
        Random LED layouts per parameter combination, >= 1.
    seed : int
        Sweep seed, root of every per-run seed (see :mod:`isci.sweep.seeds`).
    params : list of (name, values)
        Parameter grid, in the order given on the command line.
    pipeline : str
        Name of the run function in :data:`isci.sweep.pipeline.PIPELINES` ("paper" by default;
        "stand-in" is a fast synthetic pipeline for testing the machinery).
    scenario_source : str or None
        Where the scenario came from (informational only; not compared on resume).
    """

    scenario: dict
    layouts: int
    seed: int = 0
    params: list[tuple[str, list[Any]]] = field(default_factory=list)
    pipeline: str = "paper"
    scenario_source: str | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        scenario_path: str | None,
        layouts: int,
        seed: int = 0,
        params: list[str] | None = None,
        pipeline: str = "paper",
        overrides: dict[str, Any] | None = None,
    ) -> "SweepSpec":
        """Build and validate a spec from command-line style arguments.

        ``overrides`` (``{"dotted.field": value}``, from ``--set``) are applied to the base
        scenario before it is stored. Every parameter combination is validated against the
        scenario schema here, so an unknown field or an invalid value fails before any run
        starts (``InputError``).
        """
        if pipeline == "office-day" and not scenario_path:  # default: the embedded examples/office.toml
            sc = office_scenario()
            if overrides:
                sc = sc.with_overrides(overrides)
        elif overrides and len(inspect.signature(load_scenario).parameters) >= 2:
            sc = load_scenario(scenario_path, overrides)  # the library applies them before validating
        else:
            sc = load_scenario(scenario_path) if scenario_path else default_scenario()
            if overrides:
                sc = sc.with_overrides(overrides)
        parsed = [parse_param(p) for p in (params or [])]
        names = [n for n, _ in parsed]
        if len(set(names)) != len(names):
            raise InputError("--param", names, "each parameter may be given once")
        spec = cls(
            scenario=sc.to_dict(),
            layouts=int(layouts),
            seed=int(seed),
            params=parsed,
            pipeline=pipeline,
            scenario_source=scenario_path or ("embedded:office.toml" if pipeline == "office-day"
                                              else "embedded:paper.toml"),
        )
        spec.validate()
        return spec

    def validate(self) -> None:
        """Check counts and that every combination gives a valid scenario."""
        if not isinstance(self.layouts, int) or self.layouts < 1:
            raise InputError("--layouts", self.layouts, "must be an integer >= 1")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise InputError("--seed", self.seed, "must be an integer >= 0")
        if self.pipeline not in PIPELINE_NAMES:
            raise InputError("--pipeline", self.pipeline, f"must be one of {sorted(PIPELINE_NAMES)}")
        base = self.base_scenario()
        for combo in range(self.n_combos):
            params = self.combo_params(combo)
            try:
                base.with_overrides(params)
            except InputError as err:
                given = ", ".join(f"{k}={json.dumps(v)}" for k, v in params.items())
                raise InputError("--param", given, f"gives an invalid scenario ({err})") from None

    # ------------------------------------------------------------------ grid
    @property
    def n_combos(self) -> int:
        """Number of parameter combinations (1 without ``--param``)."""
        return math.prod(len(v) for _, v in self.params) if self.params else 1

    @property
    def n_runs(self) -> int:
        """Total runs: ``layouts * n_combos``."""
        return self.layouts * self.n_combos

    @property
    def param_names(self) -> list[str]:
        return [n for n, _ in self.params]

    def combo_params(self, combo_index: int) -> dict[str, Any]:
        """Overrides of combination ``combo_index`` (row-major over ``params``, last fastest)."""
        if not self.params:
            return {}
        if not 0 <= combo_index < self.n_combos:
            raise IndexError(combo_index)
        picked, rest = {}, combo_index
        for name, values in reversed(self.params):  # mixed-radix digits, last parameter fastest
            rest, digit = divmod(rest, len(values))
            picked[name] = values[digit]
        return {n: picked[n] for n in self.param_names}

    def task(self, run_id: int) -> RunTask:
        """The run with id ``run_id`` (``InputError`` if out of range)."""
        if isinstance(run_id, bool) or not isinstance(run_id, int) or not 0 <= run_id < self.n_runs:
            raise InputError("RUN_ID", run_id, f"must be an integer in [0, {self.n_runs - 1}]")
        layout, combo = divmod(run_id, self.n_combos)
        return RunTask(run_id, combo, layout, self.combo_params(combo))

    def tasks(self) -> list[RunTask]:
        """All runs, in ``run_id`` order."""
        return [self.task(i) for i in range(self.n_runs)]

    def base_scenario(self) -> Scenario:
        return scenario_from_dict(self.scenario)

    # ------------------------------------------------------------------ persistence
    def identity(self) -> dict:
        """The fields that must match for a restart to resume this sweep (not ``layouts``)."""
        return {
            "scenario": self.scenario,
            "seed": self.seed,
            "params": [[n, list(v)] for n, v in self.params],
            "pipeline": self.pipeline,
        }

    def to_json_dict(self) -> dict:
        return {
            "version": SPEC_VERSION,
            "layouts": self.layouts,
            "n_combos": self.n_combos,
            "n_runs": self.n_runs,
            "run_id": "layout_index * n_combos + combo_index",
            "seeds": "SeedSequence([seed, layout_index]) -> leds_seed, run_seed (isci.sweep.seeds)",
            "scenario_source": self.scenario_source,
            **self.identity(),
        }

    @classmethod
    def from_json_dict(cls, d: dict) -> "SweepSpec":
        if d.get("version") != SPEC_VERSION:
            raise InputError(SPEC_FILE, d.get("version"), f"unsupported sweep spec version (expected {SPEC_VERSION})")
        return cls(
            scenario=d["scenario"],
            layouts=int(d["layouts"]),
            seed=int(d["seed"]),
            params=[(str(n), list(v)) for n, v in d["params"]],
            pipeline=d["pipeline"],
            scenario_source=d.get("scenario_source"),
        )

    @classmethod
    def load(cls, directory: str | Path) -> "SweepSpec":
        """Read ``DIR/sweep.json`` (``InputError`` when missing or malformed)."""
        p = Path(directory)
        if not p.is_dir():
            raise InputError("DIR", str(directory), "sweep directory not found")
        f = p / SPEC_FILE
        if not f.is_file():
            raise InputError("DIR", str(directory), f"no {SPEC_FILE}: not a sweep directory")
        try:
            d = json.loads(f.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise InputError(SPEC_FILE, str(f), f"malformed JSON: {' '.join(str(err).split())}") from None
        except OSError as err:
            raise InputError(SPEC_FILE, str(f), f"cannot be read: {err.strerror or err}") from None
        if not isinstance(d, dict):
            raise InputError(SPEC_FILE, str(f), f"malformed sweep spec: expected a JSON object, got {type(d).__name__}")
        try:
            spec = cls.from_json_dict(d)
        except KeyError as err:
            raise InputError(SPEC_FILE, str(f), f"malformed sweep spec: missing key {err}") from None
        except (TypeError, ValueError, AttributeError) as err:
            raise InputError(SPEC_FILE, str(f), f"malformed sweep spec: {' '.join(str(err).split())}") from None
        if not isinstance(spec.scenario, dict) or not isinstance(spec.pipeline, str):
            raise InputError(SPEC_FILE, str(f), "malformed sweep spec: 'scenario' must be an object, 'pipeline' a string")
        try:
            spec.validate()
        except InputError as err:
            raise InputError(SPEC_FILE, str(f), f"malformed sweep spec: {err}") from None
        return spec

    def same_sweep(self, other: "SweepSpec") -> bool:
        """True when ``other`` describes the same runs (layouts may differ)."""
        a = json.dumps(self.identity(), sort_keys=True)
        b = json.dumps(other.identity(), sort_keys=True)
        return a == b
