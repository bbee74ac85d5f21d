"""Efficacy calibration: the embedded eta is what the documented calibration gives."""

from __future__ import annotations

import pytest

from isci.errors import InputError
from isci.reporting.fit_layout import PAPER_ENHANCED_POWER_W, calibrate_efficacy
from isci.optimize import solve_modes
from isci.system import System


def test_embedded_eta_is_the_calibrated_one(paper):
    cal = calibrate_efficacy(paper, PAPER_ENHANCED_POWER_W)
    # the bisection's own result meets its target ...
    assert cal["enhanced_total_power_w"] == pytest.approx(PAPER_ENHANCED_POWER_W, abs=1e-3)
    # ... an independent solve at the embedded eta gives the paper's optimum to the 4 digits kept
    r = solve_modes(System(paper))["enhanced"]
    assert r.status == "optimal"
    assert r.total_power_w == pytest.approx(PAPER_ENHANCED_POWER_W, abs=0.01)
    assert paper.leds.eta_lm_per_w == pytest.approx(cal["eta_lm_per_w"], abs=0.01)


def test_calibration_is_monotone_and_reports_unreachable_targets(paper):
    a = calibrate_efficacy(paper, 280.0)
    b = calibrate_efficacy(paper, 320.0)
    assert a["eta_lm_per_w"] > b["eta_lm_per_w"]  # less power needs more lux per watt
    with pytest.raises(InputError, match=r"target unreachable.*\[80, 640\] W"):
        calibrate_efficacy(paper, 1.0)  # below 8 x p_min = 80 W
    with pytest.raises(InputError, match="target unreachable"):
        calibrate_efficacy(paper, 81.0)  # inside [80, 640] W but never met: the range found is given
