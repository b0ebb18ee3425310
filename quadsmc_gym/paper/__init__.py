"""The paper's experiments (section 4): flights, Tables 2-4, figures and the report.

:func:`~quadsmc_gym.paper.run.run_paper` is ``quadsmc paper``;
:func:`~quadsmc_gym.paper.compare.compare` is ``quadsmc compare``.
"""
