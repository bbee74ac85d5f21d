"""Resource guards: refuse a scenario or a batch whose arrays would not fit in memory.

Before the receiving-plane grid, the fingerprint table, a trajectory or a localisation batch
is allocated, its peak memory is estimated from the sizes the scenario implies; above the
limit the work is refused with one :class:`~isci.errors.InputError` line that names the field,
the size it implies and what to change, e.g.::

    receiver.grid_spacing_m = 1e-05: implies 1.9 TiB for the receiving-plane grid
    (L = 250,000,000,000 points x M = 8 LEDs); the memory limit is 3.1 GiB
    (ISCI_MEMORY_LIMIT, default 50 % of the available memory): use a coarser receiver.grid_spacing_m

so that no scenario file gets the process killed by the kernel (or thrashing in swap).

The limit
---------
``ISCI_MEMORY_LIMIT`` (environment): bytes (``2000000000``), with a unit (``500M``, ``2GiB``,
``1.5GB``: powers of 1024 for ``K/M/G/T`` with or without ``iB``, powers of 1000 for ``kB/MB/GB/TB``)
or a percentage of the available memory (``25%``). Default: 50 % of the available memory,
read from ``/proc/meminfo`` (``MemAvailable``) and capped by a cgroup v2 limit
(``memory.max - memory.current``) when the process runs in one; fallback
``os.sysconf`` (available physical pages) and, failing that, 4 GiB.

Time
----
``ISCI_TIME_LIMIT`` (environment; seconds, or ``90s``, ``20min``, ``2h``; default: none) refuses
a table, trajectory or batch whose order-of-magnitude time estimate exceeds it. There is no
default: estimates are per-unit costs measured on a loaded machine, and slow is not dangerous.

The estimates
-------------
Each estimate is an upper bound of the peak measured with :mod:`tracemalloc` (which sees
NumPy's allocations) on small and medium sizes, fitted per term and rounded up
(``tests/test_resources.py`` re-measures it on a few sizes and checks the bound;
``docs/scenario.md`` lists the measurements). The coefficients are bytes per element of the
named array sizes; they are conservative by design: a refusal just above the real need is
harmless, an allocation beyond the limit is not.

Layer 0: imports nothing from isci but :mod:`isci.errors`.
"""

from __future__ import annotations

import math
import os
import re

from .errors import InputError

__all__ = [
    "available_memory_bytes",
    "memory_limit_bytes",
    "format_bytes",
    "require",
    "grid_shape",
    "grid_bytes",
    "check_grid",
    "floor_shape",
    "body_patch_count",
    "table_terms",
    "table_bytes",
    "check_table",
    "trajectory_steps",
    "check_trajectory",
    "trajectory_bytes",
    "batch_bytes",
    "check_batch",
    "ENV_VAR",
    "TIME_ENV_VAR",
    "time_limit_s",
    "require_time",
    "table_seconds",
    "scenario_sizes",
    "check_scenario",
]

ENV_VAR = "ISCI_MEMORY_LIMIT"
DEFAULT_FRACTION = 0.5
FALLBACK_AVAILABLE = 4 * 2**30

_UNITS = {"": 1, "b": 1, "k": 2**10, "kib": 2**10, "m": 2**20, "mib": 2**20, "g": 2**30, "gib": 2**30,
          "t": 2**40, "tib": 2**40, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12}


# ---------------------------------------------------------------------------- the limit
def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_available() -> int | None:
    """Room left under a cgroup v2 memory limit (``memory.max - memory.current``), if any."""
    try:
        with open("/proc/self/cgroup") as fh:
            rel = next((ln.strip().split("::", 1)[1] for ln in fh if ln.startswith("0::")), None)
        if rel is None:
            return None
        base = os.path.join("/sys/fs/cgroup", rel.lstrip("/"))
        with open(os.path.join(base, "memory.max")) as fh:
            mx = fh.read().strip()
        if mx == "max":
            return None
        with open(os.path.join(base, "memory.current")) as fh:
            cur = int(fh.read().strip())
        return max(int(mx) - cur, 0)
    except (OSError, ValueError, StopIteration):
        return None


def available_memory_bytes() -> int:
    """Memory available to this process now, bytes (see the module docstring)."""
    avail = _meminfo_available()
    if avail is None:
        try:
            avail = int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            avail = None
    if avail is None or avail <= 0:
        avail = FALLBACK_AVAILABLE
    cg = _cgroup_available()
    return min(avail, cg) if cg is not None else avail


def parse_limit(text: str, available: int | None = None) -> int:
    """Bytes of an ``ISCI_MEMORY_LIMIT`` value (``"2GiB"``, ``"500M"``, ``"25%"``, ``"1e9"``)."""
    s = str(text).strip()
    m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*(%|[A-Za-z]*)", s)
    if not m:
        raise InputError(ENV_VAR, text, "must be bytes, a size such as 500M or 2GiB, or a percentage such as 25%")
    value, unit = float(m.group(1)), m.group(2).lower()
    if unit == "%":
        if not 0 < value <= 100:
            raise InputError(ENV_VAR, text, "a percentage must lie in (0, 100]")
        return int(value / 100.0 * (available if available is not None else available_memory_bytes()))
    if unit not in _UNITS:
        raise InputError(ENV_VAR, text, f"unknown unit {m.group(2)!r} (use K, M, G, T, KiB..TiB or kB..TB)")
    n = value * _UNITS[unit]
    if not math.isfinite(n) or n < 1:
        raise InputError(ENV_VAR, text, "must be at least 1 byte")
    return int(n)


def memory_limit_bytes() -> int:
    """The memory limit in force: ``ISCI_MEMORY_LIMIT`` or 50 % of the available memory, bytes."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return parse_limit(env)
    return int(DEFAULT_FRACTION * available_memory_bytes())


def format_bytes(n: float) -> str:
    """``1.8 TiB``-style size (powers of 1024)."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n:.1f} EiB"  # pragma: no cover


def _count(n: float) -> str:
    return f"{n:,.0f}" if n < 1e15 else f"{n:.3g}"


def require(field: str, value, nbytes: float, what: str, fix: str, limit: int | None = None) -> None:
    """Raise :class:`InputError` when ``nbytes`` exceeds the memory limit.

    Parameters
    ----------
    field, value : the scenario field (or CLI option) that sets the size, and its value.
    nbytes : estimated peak memory, bytes (may be inf).
    what : what would be allocated, with its sizes ("the receiving-plane grid (L = ..., M = ...)").
    fix : what to change ("use a coarser receiver.grid_spacing_m").
    """
    lim = memory_limit_bytes() if limit is None else int(limit)
    if not nbytes <= lim:  # also catches nan / inf
        size = format_bytes(nbytes) if math.isfinite(nbytes) else "more memory than exists"
        src = ENV_VAR if os.environ.get(ENV_VAR, "").strip() else f"{ENV_VAR}, default 50 % of the available memory"
        raise InputError(field, value, f"implies {size} for {what}; the memory limit is {format_bytes(lim)} "
                                       f"({src}): {fix}")


TIME_ENV_VAR = "ISCI_TIME_LIMIT"
_TIME_UNITS = {"": 1.0, "s": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0}


def time_limit_s() -> float | None:
    """The optional time limit (``ISCI_TIME_LIMIT``: seconds, or ``90s``, ``20min``, ``2h``); None = no limit."""
    env = os.environ.get(TIME_ENV_VAR, "").strip()
    if not env:
        return None
    m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)", env)
    if not m or m.group(2).lower() not in _TIME_UNITS or not float(m.group(1)) > 0:
        raise InputError(TIME_ENV_VAR, env, "must be a positive duration such as 600, 90s, 20min or 2h")
    return float(m.group(1)) * _TIME_UNITS[m.group(2).lower()]


def require_time(field: str, value, seconds: float, what: str, fix: str) -> None:
    """Raise :class:`InputError` when the estimated ``seconds`` exceed ``ISCI_TIME_LIMIT`` (if set).

    Time estimates are order-of-magnitude (per-unit costs measured on a loaded 2-core machine;
    a quiet machine is faster), so there is no default time limit: a slow run is not a
    dangerous one. They exist so that batch jobs can refuse work that cannot finish in their slot.
    """
    lim = time_limit_s()
    if lim is not None and not seconds <= lim:
        est = f"about {seconds:.3g} s" if math.isfinite(seconds) else "unbounded time"
        raise InputError(field, value, f"implies {est} for {what} (estimate); the time limit is {lim:g} s "
                                       f"({TIME_ENV_VAR}): {fix}")


# ---------------------------------------------------------------------------- the receiving-plane grid
#: bytes per (grid point x LED): gain and illum_per_w (2 x 8 B) plus the LOS temporaries
#: (physics.channel: distances, cosines, masks) and the optimiser's (L_I, M) copies
GRID_BYTES_PER_POINT_LED = 80.0
#: bytes per grid point: xy, rx_xyz, meshgrid, masks, SNR / illuminance maps and region statistics
GRID_BYTES_PER_POINT = 160.0
_BASE_BYTES = 8 * 2**20  # solver workspaces, the hull/MEC/MIC, Python objects


def grid_shape(length_m: float, width_m: float, spacing_m: float) -> tuple[float, float]:
    """(nx, ny) of :func:`isci.geometry.grid_points` as floats (no overflow for tiny spacings)."""
    def n(side: float) -> float:
        r = side / spacing_m
        return max(1.0, float(round(r))) if math.isfinite(r) and r < 1e300 else math.inf
    return n(length_m), n(width_m)


def grid_bytes(n_points: float, n_leds: int) -> float:
    """Peak bytes of a System with ``n_points`` grid points and ``n_leds`` LEDs, evaluated."""
    return _BASE_BYTES + n_points * (GRID_BYTES_PER_POINT + GRID_BYTES_PER_POINT_LED * n_leds)


def check_grid(scenario, n_leds: int, limit: int | None = None) -> None:
    """Refuse a receiving-plane grid (``receiver.grid_spacing_m`` in this room) above the limit."""
    r = scenario.room
    s = scenario.receiver.grid_spacing_m
    nx, ny = grid_shape(r.length_m, r.width_m, s)
    L = nx * ny
    field = "receiver.grid_spacing_m"
    require(field, s, grid_bytes(L, n_leds),
            f"the receiving-plane grid (L = {_count(L)} points = {_count(nx)} x {_count(ny)}, M = {n_leds} LEDs, "
            f"room {r.length_m} x {r.width_m} m)",
            f"use a coarser {field} (or a smaller room)", limit)


# ---------------------------------------------------------------------------- the fingerprint table
#: bytes per (candidate x LED x PD): D, the three prefix-sum layouts (2 values each), the weight
#: temporary, the lattice output and window sums, the localiser's table copies
TABLE_BYTES_PER_KMN = 120.0
#: bytes per (candidate x ceiling point): the separable floor factors a, b and their temporaries
TABLE_BYTES_PER_KS = 100.0
#: bytes per (lattice point x LED x PD): top-face factor product and its 2-D prefix sum
LATTICE_BYTES_PER_POINT_MN = 24.0
#: bytes per (lattice column x patch row x ceiling point) of a side-face slab (<= 4,096 columns)
SLAB_BYTES = 48.0
#: bytes per (block position x ceiling point x floor row): ragged shadow rows of a removal block
SHADOW_BYTES_PER_ROW = 40.0
#: bytes per (block position x patch x ceiling point): direct body sums (no lattice)
DIRECT_BYTES_PER_PATCH = 72.0
#: bytes per body patch: offsets, normals, areas, face labels and their construction lists
PATCH_BYTES = 260.0
_TABLE_BLOCK = 256  # positions per removal block (4 x SensingModel.block)
_SLAB = 4096  # lattice columns per slab (sensing.body.lattice_body_gain)


def floor_shape(length_m: float, width_m: float, side_m: float) -> tuple[float, float]:
    """(nx, ny) of :class:`isci.sensing.nlos.FloorGrid` as floats."""
    def n(side: float) -> float:
        r = side / side_m
        return max(1.0, float(math.floor(r + 1e-9))) if math.isfinite(r) and r < 1e300 else math.inf
    return n(length_m), n(width_m)


def body_patch_count(width_m: float, depth_m: float, height_m: float, patch_m: float) -> tuple[float, tuple]:
    """Number of body patches (top + four sides) of :class:`isci.sensing.body.BodyPatches` and
    the patch counts along x, y, z."""
    def n(length: float) -> float:
        r = length / patch_m
        return max(1.0, float(math.ceil(r - 1e-9))) if math.isfinite(r) and r < 1e300 else math.inf
    a, b, c = n(width_m), n(depth_m), n(height_m)
    return a * b + 2 * b * c + 2 * a * c, (a, b, c)


def _commensurate(side: float, pitch: float) -> float | None:
    r = side / pitch
    ri = round(r) if math.isfinite(r) and r < 1e300 else None
    return float(ri) if ri is not None and ri >= 1 and abs(r - ri) < 1e-9 * max(1.0, r) else None


def table_terms(scenario, M: int, N: int) -> dict:
    """Sizes and the memory terms (bytes) of building the fingerprint table and its localiser."""
    r, s, u = scenario.room, scenario.sensing, scenario.user
    nx, ny = floor_shape(r.length_m, r.width_m, s.floor_element_m)
    K = nx * ny
    S = M + N
    P, (pa, pb, pc) = body_patch_count(u.width_m, u.depth_m, u.height_m, u.patch_m)
    B = min(_TABLE_BLOCK, K)
    terms = {"floor": TABLE_BYTES_PER_KMN * K * M * N + TABLE_BYTES_PER_KS * K * S
             + SHADOW_BYTES_PER_ROW * B * S * ny}
    lattice = None
    if math.isfinite(P):
        rx = _commensurate(s.floor_element_m, u.width_m / pa)
        ry = _commensurate(s.floor_element_m, u.depth_m / pb)
        if rx is not None and ry is not None:
            nxl, nyl = (nx - 1) * rx + pa, (ny - 1) * ry + pb
            lattice = (nxl + 1) * (nyl + 1)
            cols = max(nx * nyl, nxl * ny)
            terms["patches"] = (PATCH_BYTES * P + LATTICE_BYTES_PER_POINT_MN * lattice * M * N
                                + SLAB_BYTES * min(_SLAB, cols) * pc * S)
    if lattice is None:
        terms["patches"] = PATCH_BYTES * P + DIRECT_BYTES_PER_PATCH * B * P * S
    return {"nx": nx, "ny": ny, "K": K, "P": P, "lattice": lattice, **terms,
            "total": _BASE_BYTES + terms["floor"] + terms["patches"]}


def table_bytes(scenario, M: int, N: int) -> float:
    """Peak bytes of building the fingerprint table of ``scenario`` with M LEDs and N PDs."""
    return table_terms(scenario, M, N)["total"]


#: seconds per (candidate x ceiling point x floor row): shadow removal (measured 1.4-2e-7, loaded)
TABLE_S_PER_SHADOW_ROW = 2e-7
#: seconds per (candidate x patch x ceiling point): direct body sums (measured 6.6-8e-8, loaded)
TABLE_S_PER_DIRECT_PATCH = 1e-7


def table_seconds(scenario, M: int, N: int) -> float:
    """Order-of-magnitude time of building the fingerprint table, s."""
    t = table_terms(scenario, M, N)
    sec = TABLE_S_PER_SHADOW_ROW * t["K"] * (M + N) * t["ny"]
    if t["lattice"] is None:
        sec += TABLE_S_PER_DIRECT_PATCH * t["K"] * t["P"] * (M + N)
    return sec


def check_table(scenario, M: int, N: int, limit: int | None = None) -> None:
    """Refuse a fingerprint table (``sensing.floor_element_m``, ``user.patch_m``) above the limit."""
    s, u = scenario.sensing, scenario.user
    t = table_terms(scenario, M, N)
    if not t["patches"] < t["floor"]:  # the body patches dominate: name user.patch_m
        require("user.patch_m", u.patch_m, t["total"],
                f"the body patches of the fingerprint table ({_count(t['P'])} patches of the "
                f"{u.width_m} x {u.depth_m} x {u.height_m} m body)", "use a larger user.patch_m", limit)
    require("sensing.floor_element_m", s.floor_element_m, t["total"],
            f"the fingerprint table (K = {_count(t['K'])} floor elements = {_count(t['nx'])} x {_count(t['ny'])}, "
            f"M = {M} LEDs, N = {N} PDs)", "use a larger sensing.floor_element_m (or a smaller room)", limit)
    require_time("sensing.floor_element_m", s.floor_element_m, table_seconds(scenario, M, N),
                 f"the fingerprint table (K = {_count(t['K'])} floor elements, {_count(t['P'])} body patches)",
                 "use a larger sensing.floor_element_m or user.patch_m")


# ---------------------------------------------------------------------------- trajectories
#: bytes per simulated time step: the trajectory (t, xy, phase), the timeline arrays and
#: records of the closed loop, the per-step powers and measurements (measured: ~1.1 kB)
STEP_BYTES = 2048.0
#: the closed loop's fixed part: localisers of the mode powers, measurement caches (measured: ~45 MiB)
LOOP_BYTES = 96 * 2**20
#: seconds per simulated step (measured ~5e-4 s, loaded)
STEP_SECONDS = 1e-3


def trajectory_steps(scenario) -> tuple[float, str, float]:
    """Upper bound of the number of time steps of the scenario's trajectory.

    Returns ``(steps, field, duration_s)`` with the field that sets the duration.
    representative: the phase durations plus four walks (enter, approach, depart, exit; each
    at most twice the room's diagonal at ``walk_speed_m_s``); rwp: ``duration_s``; csv: one
    step per line (bounded by the file size, at least 4 bytes per line).
    """
    t, r = scenario.trajectory, scenario.room
    if t.kind == "representative":
        diag = math.hypot(r.length_m, r.width_m)
        walks = 4 * 2 * diag / t.walk_speed_m_s
        parts = {"trajectory.wander_s": t.wander_s, "trajectory.dwell_s": t.dwell_s,
                 "trajectory.wander_back_s": t.wander_back_s, "trajectory.empty_before_s": t.empty_before_s,
                 "trajectory.empty_after_s": t.empty_after_s}
        dur = sum(parts.values()) + walks
        field = max(parts, key=parts.get)
        if walks > parts[field]:
            field = "trajectory.walk_speed_m_s"
        return dur / t.dt_s + 1, field, dur
    if t.kind == "rwp":
        return t.duration_s / t.dt_s + 1, "trajectory.duration_s", t.duration_s
    try:
        size = os.stat(t.csv_path).st_size
    except (OSError, TypeError, ValueError):
        size = 0
    return size / 4.0 + 1, "trajectory.csv_path", math.nan


def trajectory_bytes(steps: float) -> float:
    """Peak bytes of generating and simulating ``steps`` time steps (on top of the table)."""
    return _BASE_BYTES + LOOP_BYTES + STEP_BYTES * steps


def check_trajectory(scenario, limit: int | None = None) -> None:
    """Refuse a trajectory whose steps (duration / dt) would exceed the memory limit."""
    t = scenario.trajectory
    steps, field, dur = trajectory_steps(scenario)
    if field == "trajectory.csv_path":
        value, what, fix = t.csv_path, f"the trajectory (up to {_count(steps)} CSV lines)", "use a shorter track file"
    else:
        value = getattr(t, field.split(".")[1])
        what = f"the trajectory ({_count(steps)} steps = {dur:.6g} s / trajectory.dt_s = {t.dt_s} s)"
        fix = f"shorten {field} or use a larger trajectory.dt_s"
    require(field, value, trajectory_bytes(steps), what, fix, limit)
    require_time(field, value, STEP_SECONDS * steps, what, fix)


# ---------------------------------------------------------------------------- batches
#: bytes per located position: the positions, change tensors, noise, features, the k-d-tree
#: query and the estimates (measured: ~1.1 kB at M = N = 8)
BATCH_BYTES_PER_POSITION = 1024.0
BATCH_BYTES_PER_POSITION_MN = 16.0
_MEASURE_BLOCK = 64  # positions per change-tensor block (SensingModel.block)
#: seconds per located position, plus per (patch x ceiling point) of its direct body sum
#: (measured ~0.8 ms per position at 924 patches, M = N = 8, loaded)
BATCH_S_PER_POSITION = 2e-4
BATCH_S_PER_PATCH = 5e-8


def batch_bytes(n: float, M: int, N: int, patches: float = 0.0, floor_rows: float = 0.0) -> float:
    """Peak bytes of measuring and locating ``n`` positions at once (on top of the table).

    ``patches`` and ``floor_rows`` size the per-block temporaries of the change tensors (the
    direct body sums and the shadow rows of one block of 64 positions).
    """
    S = M + N
    B = min(_MEASURE_BLOCK, n)
    block = DIRECT_BYTES_PER_PATCH * B * patches * S + SHADOW_BYTES_PER_ROW * B * S * floor_rows
    return _BASE_BYTES + block + n * (BATCH_BYTES_PER_POSITION + BATCH_BYTES_PER_POSITION_MN * M * N)


def check_batch(field: str, n: float, M: int, N: int, patches: float = 0.0, floor_rows: float = 0.0,
                limit: int | None = None) -> None:
    """Refuse a localisation batch of ``n`` positions (``--positions``) above the limit."""
    what = f"a batch of {_count(n)} located positions (M = {M} LEDs, N = {N} PDs)"
    require(field, n, batch_bytes(n, M, N, patches, floor_rows), what, f"use a smaller {field}", limit)
    require_time(field, n, n * (BATCH_S_PER_POSITION + BATCH_S_PER_PATCH * patches * (M + N)), what,
                 f"use a smaller {field}")


# ---------------------------------------------------------------------------- everything at once
def scenario_sizes(scenario) -> tuple[int, int]:
    """(M LEDs, N sensing PDs) of a scenario, without building its geometry."""
    led = scenario.leds
    M = len(led.positions_m) if led.layout == "explicit" and led.positions_m else int(led.count or 0)
    s = scenario.sensing
    N = len(s.pd_positions_m) if s.pd_layout == "explicit" and s.pd_positions_m else M
    return M, N


def check_scenario(scenario, sensing: bool = True, trajectory: bool = True, limit: int | None = None) -> None:
    """Every guard a full run of ``scenario`` meets (grid, table, trajectory), without allocating.

    For callers that validate many scenarios up front (a sweep's parameter combinations) or
    must refuse before creating output; ``System.check_resources`` is the same for a built system.
    """
    M, N = scenario_sizes(scenario)
    check_grid(scenario, M, limit)
    if sensing:
        check_table(scenario, M, N, limit)
    if trajectory:
        check_trajectory(scenario, limit)
