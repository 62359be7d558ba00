"""Exports (SPEC 10, ``docs/export.md``):

* :mod:`apt_warp.export.terrain_usd` -- the course heightfield as a USD mesh (``--task export-terrain``)
* :mod:`apt_warp.export.rollout_usd` -- a policy rollout as a USD stage, every link time-sampled
* :mod:`apt_warp.export.onnx_policy` -- the deployable policy graph (actor, estimator, decoders, PD target)
* :mod:`apt_warp.export.policy_io` -- the teacher actor from a checkpoint, or freshly initialised

Submodules import their heavy dependencies (pxr, onnx) lazily; import them directly.
"""
