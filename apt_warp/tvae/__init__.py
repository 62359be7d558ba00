"""TVAE representation learning (SPEC 5): state encoder, per-gait torque decoders, frozen RL prior.

Heavy imports (torch) happen when a submodule is imported, not here.
"""
