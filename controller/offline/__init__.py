"""Scenarios and offline tools: nothing here runs in a live controller.

:mod:`~controller.offline.scenario` (scenario files), :mod:`~controller.offline.lockstep` (the
pipeline and a plant in lockstep, faster than real time; its compiled blocks in
:mod:`~controller.offline._lockstep`), :mod:`~controller.offline.scenario_metrics` (the paper's
claims as numbers), :mod:`~controller.offline.plots`, :mod:`~controller.offline.tracking`
(flexible against rigid inversion on a plant) and :mod:`~controller.offline.weight_search`
(the paper's brute-force search for redefinition weights).
"""
