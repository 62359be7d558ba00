"""Evaluation of trained policies as the paper measures them (SPEC 9; docs/eval.md).

:mod:`apt_warp.eval.metrics` holds the metric formulas (pure functions), :mod:`apt_warp.eval.rollout`
one evaluation run in the env, :mod:`apt_warp.eval.plots` the PNG; ``train.py --task eval`` ties
them together (:mod:`apt_warp.tasks.eval`).
"""
