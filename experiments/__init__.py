"""Research probes, one question each; run as modules from the repository root (``python -m experiments.NAME``)."""

from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def write_cpu_rows(name: str, args, rows: list, columns, **meta) -> Path:
    """Print the CPU's name and the table of ``rows``, and write them with ``args`` (but ``out``) and
    ``meta`` to ``args.out`` or ``RESULTS_DIR/<name>_cpu.json``; returns the path."""
    from bench.common import card_tag, device_name, print_table, write_json

    print(f"device: {device_name('cpu')}")
    print_table(rows, columns)
    out = Path(args.out) if args.out else RESULTS_DIR / f"{name}_{card_tag('cpu')}.json"
    write_json(out, {"device": device_name("cpu"), **meta,
                     "args": {k: v for k, v in vars(args).items() if k != "out"}, "rows": rows})
    return out


def cpu_decoders(parser, checkpoint: str, decoders: str):
    """The TVAE decoders of ``decoders`` on the CPU (2 threads) for a probe that runs ``checkpoint``'s policy;
    ``parser.error`` where either file is missing."""
    from bench.common import init_bench

    for path in (checkpoint, decoders):
        if not Path(path).is_file():
            parser.error(f"not found: {path}")
    from apt_warp.tvae.frozen import FrozenDecoders

    init_bench("cpu", cpu_threads=2)
    return FrozenDecoders.from_artifact(decoders, device="cpu")
