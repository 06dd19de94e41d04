"""``flowdir bench`` and ``flowdir bench accuracy``: accuracy and time against ground truth."""

from __future__ import annotations

import csv

import click

from ..motion import FlowdirError
from .common import cli


@cli.group()
def bench() -> None:
    """Benchmarks: accuracy against ground truth."""


@bench.command("accuracy")
@click.option(
    "--data",
    "data",
    multiple=True,
    type=click.Path(file_okay=False),
    help="Data set folder in Middlebury, Sintel (<pair>/frame0.png, frame1.png, flow.flo) "
    "or KITTI (image_2/, flow_occ/) layout (repeatable). Default: ../shared/data/middlebury "
    "from the repository root, or $FLOWDIR_MIDDLEBURY.",
)
@click.option(
    "--methods",
    "method_list",
    default="",
    help="Comma-separated method names (default: all; see 'flowdir methods').",
)
@click.option(
    "--synthetic/--no-synthetic",
    default=True,
    show_default=True,
    help="Also run the built-in synthetic suite (exact ground truth).",
)
@click.option(
    "--repeat",
    type=click.IntRange(1),
    default=3,
    show_default=True,
    help="Timed runs per pair (after one warm-up run).",
)
@click.option(
    "--csv",
    "csv_path",
    type=click.Path(dir_okay=False),
    help="Write one row per method and pair here.",
)
def bench_accuracy(
    data: tuple[str, ...], method_list: str, synthetic: bool, repeat: int, csv_path: str | None
) -> None:
    """EPE, angular and direction error and time per pair of each method.

    Direction error counts pixels whose true motion is at least 0.5 px.
    """
    from .. import estimators, evaluate

    names = [n.strip() for n in method_list.split(",") if n.strip()] or estimators.method_names()
    for n in names:
        estimators.get_method(n)
    datasets = []
    if data:
        for d in data:
            datasets.append((str(d), evaluate.load_dataset(evaluate.find_middlebury(d))))
    else:
        found = evaluate.find_middlebury()
        if found is None:
            click.echo(
                "Middlebury data not found (no shared/data/middlebury above the repository, "
                f"no ${evaluate.DATA_ENV}); skipping it — pass --data DIR.",
                err=True,
            )
        else:
            datasets.append((str(found), evaluate.load_middlebury(found)))
    if synthetic:
        datasets.append(("synthetic suite", evaluate.synthetic_suite()))
    if not datasets:
        raise FlowdirError("nothing to run: no Middlebury data and --no-synthetic")
    all_results = []
    for label, pairs in datasets:
        click.echo(f"running {len(names)} methods on {len(pairs)} pairs of {label} …", err=True)
        results = evaluate.benchmark(pairs, names, repeat=repeat)
        all_results += [(label, r) for r in results]
        click.echo(f"\n{label}\n")
        click.echo(evaluate.markdown_table(evaluate.summarize(results)))
    if csv_path is not None:
        try:
            f = open(csv_path, "w", newline="", encoding="utf-8")
        except OSError as exc:
            raise FlowdirError(f"--csv {csv_path}: cannot write ({exc.strerror})") from None
        with f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(["data", "sequence", "method", "epe_px", "ae_deg", "direction_deg", "ms"])
            for label, r in all_results:
                w.writerow(
                    [
                        label,
                        r.sequence,
                        r.method,
                        f"{r.epe:.6f}",
                        f"{r.ae:.6f}",
                        f"{r.direction:.6f}",
                        f"{r.ms:.3f}",
                    ]
                )
