"""Which TVAE decoders artefact a task runs on: the path it resolves to (``--decoders``, the ``--task tvae``
output, or the shipped file), its sha256 fingerprint, the check against the decoders a checkpoint
recorded (they are part of the dynamics its policy learned), and loading them. No torch at import, so
the tasks' ``--help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

# ``args``: a task's parsed arguments; the fields read are ``decoders`` (a path or None),
# ``stub_decoders`` (bool) and ``seed`` (the stub's seed).
DEFAULT_DECODERS = Path("artifacts/tvae/apt_module.pt")  # what --task tvae writes
# Decoders shipped with the repository, used when no --task tvae artefact exists yet.
SHIPPED_DECODERS = Path(__file__).resolve().parents[2] / "pretrained" / "tvae" / "apt_module.pt"


def decoders_source(args) -> str:
    """What the decoders are: 'stub:<seed>' or the artefact path that will be loaded."""
    if getattr(args, "stub_decoders", False):
        return f"stub:{args.seed}"
    if getattr(args, "decoders", None):
        return str(args.decoders)
    if not DEFAULT_DECODERS.is_file() and SHIPPED_DECODERS.is_file():
        return str(SHIPPED_DECODERS)
    return str(DEFAULT_DECODERS)


def decoders_fingerprint(source: str) -> str | None:
    """sha256 of the decoders artefact ``source`` (None for stub decoders or a missing file)."""
    from apt_warp.files import file_sha256

    path = Path(source)
    return None if source.startswith("stub:") or not path.is_file() else file_sha256(path)


def match_checkpoint_decoders(args, teacher_cfg: dict | None, checkpoint: str | Path) -> None:
    """Point ``args`` at the decoders a checkpoint's teacher was trained with (the decoders are part of
    its dynamics), unless ``--decoders`` / ``--stub-decoders`` say otherwise, and refuse a decoders file
    whose sha256 differs from the one the checkpoint recorded (checkpoints from before the record pass)."""
    from apt_warp.usage import UsageError

    cfg = teacher_cfg or {}
    recorded, sha = cfg.get("decoders"), cfg.get("decoders_sha256")
    if getattr(args, "stub_decoders", False) or not recorded:
        return
    if recorded.startswith("stub:"):
        if getattr(args, "decoders", None) is None:
            raise UsageError(f"{checkpoint} was trained with stub decoders ({recorded}): pass --stub-decoders "
                             f"--seed {recorded.split(':', 1)[1]}, or --decoders PATH to override")
        return
    if getattr(args, "decoders", None) is None and Path(recorded).is_file():
        args.decoders = recorded
    source = decoders_source(args)
    got = decoders_fingerprint(source)
    if sha and got and got != sha:
        raise UsageError(f"{checkpoint} was trained with the decoders {recorded} (sha256 {sha[:12]}...), but "
                         f"{source} is another file (sha256 {got[:12]}...). Pass --decoders with the teacher's "
                         f"artefact; its tau_dec is part of what the policy learned")


def load_decoders(args, device: str):
    from apt_warp.usage import UsageError
    from apt_warp.tvae.frozen import FrozenDecoders

    if getattr(args, "stub_decoders", False):
        print("[teacher] --stub-decoders: random frozen decoders (a smoke test, not a policy worth keeping)")
        return FrozenDecoders.random_init(device=device, seed=args.seed)
    path = Path(decoders_source(args))
    if path == SHIPPED_DECODERS:
        print(f"[teacher] {DEFAULT_DECODERS} not found: using the shipped decoders {path}")
    if not path.is_file():
        raise UsageError(f"frozen decoders not found: {path}. Make them with `python train.py --task tvae`, "
                         f"pass --decoders PATH, or --stub-decoders for a smoke test")
    try:
        return FrozenDecoders.from_artifact(path, device=device)
    except (ValueError, KeyError, RuntimeError) as e:
        raise UsageError(f"{path}: cannot load the frozen decoders ({e}); re-run `python train.py --task tvae`") from None
