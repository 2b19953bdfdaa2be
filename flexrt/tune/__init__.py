"""``flexrt tune``: robust multi-objective gain tuning with Optuna, in a study any number of workers share.

:mod:`~flexrt.tune.space` (what a trial sets), :mod:`~flexrt.tune.objective` (how a design is judged),
:mod:`~flexrt.tune.storage` (where a study lives), :mod:`~flexrt.tune.study` (the workers),
:mod:`~flexrt.tune.front` (the Pareto front and the picks), :mod:`~flexrt.tune.report` (the files written).
"""
