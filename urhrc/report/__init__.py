"""Figures (matplotlib) and Markdown reports: the one layer that draws.

It reads what the layers above produce (a diagnosis :class:`~urhrc.diagnose.Report`, a sweep's
results, a session log) and writes PNG and Markdown files; nothing above imports it. The
commands (``urhrc.cli`` and each layer's ``cli`` module, the command layer) call it.

* :mod:`urhrc.report.diagnose`: the diagnosis report and the before/after of an added effect;
* :mod:`urhrc.report.tune`: the Pareto figure of a sweep;
* :mod:`urhrc.report.runtime`: the Fig. 14 figure of a simulated session;
* :mod:`urhrc.report.identify`: the identification report and the paper's Figs. 4, 7-9;
* :mod:`urhrc.report.detect`: residual, thresholds and contact bands over a recording (Figs. 11-13).
"""
