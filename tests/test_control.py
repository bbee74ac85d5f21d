"""The controller's mode rule, with an injected oracle sensing model (isci.control)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from isci.control import MODES, Controller, classify_regions, mode_of_region
from isci.errors import InputError
from isci.scenario import default_scenario
from isci.system import System


class OracleLocalizer:
    """Returns the measurement itself as the estimate (NaN = nothing detected)."""

    def __init__(self, powers):
        self.powers = powers

    def locate(self, meas):
        m = np.atleast_2d(meas)
        det = np.isfinite(m).all(axis=1)
        return SimpleNamespace(detected=det, xy=np.where(det[:, None], m, np.nan))


class OracleSensing:
    def __init__(self):
        self.built = []

    def localizer(self, powers):
        self.built.append(np.asarray(powers))
        return OracleLocalizer(powers)

    def measure(self, xy, powers, rng):
        return np.full(2, np.nan) if xy is None else np.asarray(xy, float)


def fake_modes(M, fallback=()):
    return {"no_user": SimpleNamespace(powers_w=np.full(M, 10.0), fallback="no_user" in fallback, status="optimal"),
            "uniformity": SimpleNamespace(powers_w=np.full(M, 20.0), fallback="uniformity" in fallback,
                                          status="infeasible" if "uniformity" in fallback else "optimal"),
            "enhanced": SimpleNamespace(powers_w=np.full(M, 30.0), fallback="enhanced" in fallback,
                                        status="infeasible" if "enhanced" in fallback else "optimal")}


@pytest.fixture(scope="module")
def system():
    return System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25}))


def test_rule_at_hand_picked_points(system):
    reg = system.regions
    mec, mic = reg.mec, reg.mic
    # a point between the MIC and the MEC along the line through both centres
    u = (mic.center - mec.center)
    u = u / np.hypot(*u) if np.hypot(*u) > 0 else np.array([1.0, 0.0])
    ring = mic.center - u * (mic.radius + 0.05)
    outside_room = np.array([-0.3, 1.0])
    ctl = Controller(system, OracleSensing(), fake_modes(system.n_leds))
    cases = [(np.full(2, np.nan), "none", "no_user", 10.0), (mic.center, "activity", "enhanced", 30.0),
             (outside_room, "outside", "no_user", 10.0)]
    if reg.in_receiving(ring) and not reg.in_activity(ring):
        cases.append((ring, "non_activity", "uniformity", 20.0))
    for xy, region, mode, p in cases:
        d = ctl.step(xy)
        assert (d.region, d.mode) == (region, mode)
        assert np.all(d.powers_w == p) and np.all(ctl.powers_w == p)
        assert d.detected == bool(np.isfinite(xy).all())


def test_outside_mec_inside_room_is_no_user(system):
    reg = system.regions
    ctl = Controller(system, OracleSensing(), fake_modes(system.n_leds))
    # room corners farthest from the MEC centre lie outside the MEC for the paper layout
    corners = np.array([[0.01, 0.01], [4.99, 0.01], [0.01, 4.99], [4.99, 4.99]])
    far = corners[np.argmax(np.hypot(*(corners - reg.mec.center).T))]
    assert not reg.mec.contains(far)
    d = ctl.step(far)
    assert (d.region, d.mode) == ("outside", "no_user")


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1, 6), y=st.floats(-1, 6))
def test_scalar_and_vector_classification_agree(system, x, y):
    ctl = Controller(system, OracleSensing(), fake_modes(system.n_leds))
    assert ctl.region_of(x, y) == classify_regions(system.regions, [[x, y]])[0]
    d = ctl.step(np.array([x, y]))
    assert d.mode == mode_of_region(d.region)


def test_never_in_I_stays_no_user(system):
    """A scripted track along the walls outside I keeps the controller in no_user."""
    reg = system.regions
    t = np.linspace(0, 1, 200)
    corners = np.array([[0.01, 0.01], [4.99, 0.01], [0.01, 4.99], [4.99, 4.99]])
    far = corners[np.argmax(np.hypot(*(corners - reg.mec.center).T))]
    track = far + 0.05 * np.column_stack([np.cos(20 * t), np.sin(20 * t)])
    track = track[~reg.in_receiving(track)]
    assert len(track) > 50
    ctl = Controller(system, OracleSensing(), fake_modes(system.n_leds))
    modes = {ctl.step(p).mode for p in track} | {ctl.step(np.full(2, np.nan)).mode}
    assert modes == {"no_user"}


def test_fallback_flag_and_localizer_per_mode(system):
    sens = OracleSensing()
    ctl = Controller(system, sens, fake_modes(system.n_leds, fallback=("enhanced",)))
    assert len(sens.built) == 3  # one localiser per mode power vector, built once
    d = ctl.step(system.regions.mic.center)
    assert d.mode == "enhanced" and d.fallback
    assert not ctl.step(np.full(2, np.nan)).fallback
    assert len(sens.built) == 3


def test_measurement_uses_table_of_powers_in_force(system):
    """The localiser consulted is the one built for the powers applied at measurement time."""
    seen = []

    class Spy(OracleSensing):
        def localizer(self, powers):
            loc = OracleLocalizer(powers)
            orig = loc.locate

            def locate(meas, _p=np.asarray(powers)):
                seen.append(float(_p[0]))
                return orig(meas)
            loc.locate = locate
            return loc

    ctl = Controller(system, Spy(), fake_modes(system.n_leds))
    ctl.step(system.regions.mic.center)   # measured under no_user (10 W)
    ctl.step(system.regions.mic.center)   # measured under enhanced (30 W)
    ctl.step(np.full(2, np.nan))          # still under enhanced
    ctl.step(np.full(2, np.nan))          # under no_user again
    assert seen == [10.0, 30.0, 30.0, 10.0]


def test_missing_mode_is_input_error(system):
    m = fake_modes(system.n_leds)
    del m["enhanced"]
    with pytest.raises(InputError, match="missing modes"):
        Controller(system, OracleSensing(), m)


def test_modes_tuple():
    assert MODES == ("no_user", "uniformity", "enhanced")
