"""The parts of ``scripts/paper_comparison.py``, one job each.

* :mod:`comparison.common`: the study's settings, progress lines, table cells (no exo_tuner);
* :mod:`comparison.experiments`: the tuning runs and evaluations (exo_tuner);
* :mod:`comparison.figures`: the PNG figures;
* :mod:`comparison.template`: the page template ``page.md`` (named string.Template blocks);
* :mod:`comparison.page`: the page: tables and blocks put together;
* :mod:`comparison.discussion`: the paragraphs on why our numbers differ from the papers'.
"""
