"""Closed-loop evaluation: metrics of a run, simulated runs of any controller, their figures.

``metrics`` is the one definition of every figure (evaluation, shadow mode and review use it);
``runner`` drives a controller around a scenario in the simulator and records it; ``figures`` draws
(matplotlib, imported only there).
"""
