"""Fault and disturbance models of the closed-loop simulation (issue 10; docs/robustness.md).

* :mod:`.models` - :class:`FaultSet`: sensing-PD faults (dead, stuck, gain and offset drift,
  extra noise and bursts), LED faults (stuck, dead, output depreciation) and ambient light
  (a slow ramp or time series from a window or uniform, and a step), compiled from the
  scenario's ``[[faults]]`` list and applied by :func:`isci.control.simulation.simulate`.
"""

from .models import FaultSet, ambient_floor_lx, ambient_pd_gain, fault_label, parse_fault_arg

__all__ = ["FaultSet", "ambient_floor_lx", "ambient_pd_gain", "fault_label", "parse_fault_arg"]
