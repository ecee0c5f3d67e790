"""The parts of ``scripts/paper_comparison.py``, one job each.

* :mod:`comparison.common`: the study's settings, progress lines, table cells (no exo_tuner);
* :mod:`comparison.experiments`: the tuning runs and evaluations (exo_tuner);
* :mod:`comparison.figures`: the PNG figures;
* :mod:`comparison.page`: the page, rendered from the template ``page.md`` (no exo_tuner).
"""
