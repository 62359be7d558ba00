"""CUDA-graph semantics on the CPU, for tests: record the torch ops of one call at the dispatcher (views
left out, host syncs refused, RNG refused unless allowed) and replay exactly those ops later on the
recorded tensors, without running the Python code."""

import torch
import torch.utils._python_dispatch as dispatch
from torch.utils._pytree import tree_flatten

HOST_SYNC_OPS = ("_local_scalar_dense", "nonzero", "item")
# ops whose CUDA kernels read a device value on the host themselves (no _local_scalar_dense reaches the
# dispatcher): torch.normal with a tensor std checks min(std) >= 0, which broke every capture on the H100
# (experiments/results/graph_capture_probe_h100.json)
HIDDEN_SYNC_OPS = ("normal.Tensor_Tensor", "normal.float_Tensor", "normal.Tensor_Tensor_out", "normal.float_Tensor_out")
RNG_OPS = ("rand", "normal", "uniform", "bernoulli", "multinomial", "randperm", "exponential")


class Recorder(dispatch.TorchDispatchMode):
    """Appends ``("torch", func, args, kwargs, out)`` to ``tape`` for every op that is not a view.
    ``allow_rng``: a real graph replays RNG ops with fresh numbers (Philox offsets); the env's segments
    must have none, a training step may sample what it does not use."""

    def __init__(self, tape: list, allow_rng: bool = False):
        super().__init__()
        self.tape, self.allow_rng = tape, allow_rng

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        op = func.__name__.split(".")[0]
        if op in HOST_SYNC_OPS or func.__name__ in HIDDEN_SYNC_OPS:
            raise AssertionError(f"host sync ({func.__name__}) cannot be captured")
        if not self.allow_rng and any(r in op for r in RNG_OPS):
            raise AssertionError(f"RNG op {op} would replay the same numbers")
        out = func(*args, **kwargs)
        aliases = [r.alias_info for r in func._schema.returns]
        is_view = any(a is not None and not a.is_write for a in aliases)
        if not is_view and not op.startswith(("empty", "lift_fresh")):
            self.tape.append(("torch", func, args, kwargs, out))
        return out


def replay(tape: list) -> None:
    """Re-execute a tape's ops; a functional op's result goes into the tensor the recording made."""
    for kind, func, args, kwargs, out in tape:
        res = func(*args, **kwargs)
        if kind == "torch":
            for r, o in zip(tree_flatten(res)[0], tree_flatten(out)[0]):
                if isinstance(o, torch.Tensor) and r is not o:
                    o.copy_(r)
