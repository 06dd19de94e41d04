"""``flowdir methods``: the optical-flow methods and presets with their measured accuracy."""

from __future__ import annotations

import click

from .common import cli


@cli.command("methods")
@click.option(
    "--verbose", "-v", is_flag=True, help="Also list each method's parameters and their bounds."
)
def methods_cmd(verbose: bool) -> None:
    """The optical-flow methods and presets, with their measured accuracy and speed.

    EPE/AE: mean over the 8 Middlebury training pairs (gray, frame 10 → 11) of the
    mean endpoint error (px) and angular error (°); ms: median per pair; reach: the
    largest whole-frame shift of a 640×480 texture found with mean EPE < 0.5 px.
    """
    from .. import estimators

    rows = []
    for m in estimators.methods():
        meas = estimators.measured(m.name)
        rows.append(
            [
                m.name,
                m.family,
                "—" if meas is None else f"{meas.epe:.3f}",
                "—" if meas is None else f"{meas.ae:.2f}",
                "—" if meas is None else f"{meas.ms:,.0f}" if meas.ms >= 100 else f"{meas.ms:.1f}",
                "—" if meas is None or meas.reach is None else f"{meas.reach:.0f}",
                m.summary,
            ]
        )
    header = ["method", "family", "EPE px", "AE °", "ms", "reach px", "what it is"]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header) - 1)]
    for r in [header, *rows]:
        cells = [
            c.rjust(w) if 2 <= i <= 5 else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=False))
        ]
        click.echo("  ".join([*cells, r[-1]]))
        if verbose and r is not header:
            m = estimators.get_method(r[0])
            if m.fixed:
                text = ", ".join(f"{k}={v!r}" for k, v in m.fixed.items())
                click.echo(f"    pipeline: {text}")
            if m.defaults:
                text = ", ".join(
                    f"{k}={v!r}" + (f" ({m.bounds[k]})" if k in m.bounds else "")
                    for k, v in m.defaults.items()
                )
                click.echo(f"    parameters: {text}")
    meas = next((estimators.measured(m.name) for m in estimators.methods()), None)
    if meas is not None:
        click.echo(f"\nmeasured: {meas.note}\nreproduce: {meas.command}")
