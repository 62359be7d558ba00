"""Exports: USD of terrains (:mod:`apt_warp.export.terrain_usd`) and, later, rollouts and ONNX.

Submodules import their heavy dependencies (pxr, onnx) lazily; import them directly.
"""
