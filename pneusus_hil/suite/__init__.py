"""The road suite: many roads x controllers x rates, run as independent jobs and reported.

:mod:`~pneusus_hil.suite.definition` says which roads, :mod:`~pneusus_hil.suite.runner` runs
the jobs, :mod:`~pneusus_hil.suite.report` writes JSON, CSV, a Markdown summary and a heat map.
"""
