"""Lighting modes of the ISCI framework (paper Sec. III, Eqs. 11-22).

>>> from isci.optimize import solve_modes, modes_section
>>> results = solve_modes(system)            # {"no_user", "uniformity", "enhanced"} -> ModeResult
>>> section = modes_section(system, results)  # the "modes" JSON section of ``isci evaluate``

Layers: :mod:`.problems` (matrices from a System or from arrays), :mod:`.solvers` (dense LP/QP
back-ends), :mod:`.constraint_generation` (exact solves on large grids), :mod:`.diagnosis`
(infeasibility), :mod:`.modes` (the three modes, verification, fallback), :mod:`.report`.
See docs/optimisation.md.
"""

from .constraint_generation import GridResult, max_violation, solve_full, solve_grid, violations
from .diagnosis import diagnose, violation_report
from .modes import (
    DEFAULT_TOL,
    MODES,
    ModeResult,
    infeasibility_line,
    solve_enhanced,
    solve_modes,
    solve_no_user,
    solve_problem,
    solve_uniformity,
    system_problems,
    uniformity_from_system,
    enhanced_from_system,
)
from .problems import GridProblem, RowBlock, enhanced_problem, snr_per_watt, uniformity_problem, variance_matrix
from .report import modes_section, power_saving_pct, uniformity_improvement
from .solvers import BACKENDS, DEFAULT_LP_BACKEND, DEFAULT_QP_BACKEND, DenseProblem, SolverOutput, solve_dense

__all__ = [
    "solve_modes", "ModeResult", "modes_section", "infeasibility_line", "solve_uniformity", "solve_enhanced",
    "solve_no_user", "solve_problem", "system_problems", "uniformity_from_system", "enhanced_from_system", "MODES", "DEFAULT_TOL",
    "GridProblem", "RowBlock", "uniformity_problem", "enhanced_problem", "variance_matrix", "snr_per_watt",
    "solve_grid", "solve_full", "GridResult", "violations", "max_violation", "diagnose", "violation_report",
    "uniformity_improvement", "power_saving_pct", "BACKENDS", "DEFAULT_LP_BACKEND", "DEFAULT_QP_BACKEND",
    "DenseProblem", "SolverOutput", "solve_dense",
]
