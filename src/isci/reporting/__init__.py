"""Reporting: evaluate reports, the paper-vs-isci table, figures, reproduction and layout recovery.

- :mod:`isci.reporting.report`: the evaluate report and the paper comparison table.
- :mod:`isci.reporting.figures`: PNG figures (matplotlib, imported only when drawing).
- :mod:`isci.reporting.reproduce`: the paper reproduction (``isci reproduce``).
- :mod:`isci.reporting.fit_layout`: layout recovery and efficacy calibration.
"""
