"""Search the configurations of the presets on the Middlebury training pairs.

Each trial is a configuration of ``flowdir.estimators.presets.pipeline``. It is scored
by the mean over the 8 sequences of the mean EPE (gray frames 10 → 11), and timed
against the preset's raw OpenCV baseline in the same process with interleaved calls
(ABBA order), because the machine is shared and noisy: the time budget is a ratio
to the baseline, taken from the data README's figures.

    fast      ≤ 0.60 px,  ≤ 10 ms   = 1.32 × raw DIS fast   (7.6 ms)
    balanced  ≤ 0.40 px,  ≤ 60 ms   = 1.94 × raw DIS medium (31 ms)
    accurate  ≤ 0.25 px,  ≤ 2000 ms = 2.31 × raw DeepFlow   (865 ms)

Usage::

    python bench/tune_presets.py search fast --trials 250 --seed 1 --out bench/results/fast.jsonl
    python bench/tune_presets.py search fast --space local --trials 200 --seed 4 \\
        --timing-pairs 8 --out bench/results/fast_local.jsonl
    python bench/tune_presets.py search balanced --trials 250 --seed 2 \\
        --out bench/results/balanced.jsonl
    python bench/tune_presets.py search balanced --space local --trials 150 --seed 5 \\
        --out bench/results/balanced_local.jsonl
    python bench/tune_presets.py search accurate --timing-pairs 2 --out bench/results/accurate.jsonl
    python bench/tune_presets.py search horn-schunck --out bench/results/horn_schunck.jsonl
    python bench/tune_presets.py report bench/results/fast.jsonl --preset fast
    python bench/tune_presets.py final fast       # the last, hand-simplified candidates
    python bench/tune_presets.py check            # presets vs raw baselines, lighting change

``check`` also runs each method with frame1 under an illumination ramp, which
Middlebury lacks: that is what sent ``mean_normalization`` back to True.

``report`` prints the speed/accuracy front, the best configuration within the
budget, and a leave-one-sequence-out check: for each sequence, the configuration
that is best on the other seven, and its error on the held-out one.

The procedure that gave the presets (results in bench/results/): a wide random search
per preset, a dense local pass near the budget, then ``final``: a few hand-simplified
candidates (only the knobs that matter, mean normalisation on) timed on all pairs;
the preset is the most accurate candidate within the budget. ``check`` and the
synthetic suite (tests/test_estimators.py) guard against overfitting Middlebury.
Lesson from the accurate grid: the "tiles" stage of the first pass (DeepFlow in two
bands at once) only looked useful under load; DeepFlow already uses both cores, so
it was removed and its rows there are equivalent to single-band runs.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from flowdir import evaluate
from flowdir.estimators import presets
from flowdir.estimators.opencv import deepflow, dis

TARGETS = {
    # preset: (EPE px, baseline, budget as a multiple of the baseline's time)
    "fast": (0.60, "dis-fast", 10 / 7.6),
    "balanced": (0.40, "dis-medium", 60 / 31),
    "accurate": (0.25, "deepflow", 2000 / 865),
}
BASELINES = {
    "dis-fast": lambda a, b: dis(a, b, preset="fast"),
    "dis-medium": lambda a, b: dis(a, b, preset="medium"),
    "deepflow": deepflow,
}

DIS_SPACE = {
    "finest_scale": [1, 2],
    "patch_size": [6, 8, 10, 12],
    "patch_stride": [3, 4, 5, 6, 7, 8],
    "descent_iterations": [1, 2, 3, 4, 6, 8, 12, 16],
    "refine_iterations": [0, 1, 2, 3, 5],
    "refine_alpha": [5.0, 10.0, 20.0, 30.0, 40.0],
    "refine_gamma": [0.0, 5.0, 10.0, 20.0],
    "refine_delta": [1.0, 2.0, 5.0, 10.0],
    "mean_normalization": [True, False],
    "spatial_propagation": [True, False],
    "coarsest_scale": [-1, 4, 5, 6],
}
REFINE_SPACE = {
    "refine_scale": [None, None, 0.5, 1.0],
    "iterations": [1, 2, 3, 5],
    "sor_iterations": [3, 5, 8],
    "alpha": [10.0, 20.0, 40.0],
    "gamma": [0.0, 5.0, 10.0, 20.0],
    "delta": [1.0, 2.0, 5.0],
}


# The region of the fast search's front near the budget (finest scale 1, sparse patches,
# few descent iterations), searched more densely in a second pass (``--space local``).
LOCAL_FAST_SPACE = {
    "finest_scale": [1],
    "patch_size": [6, 8, 10],
    "patch_stride": [4, 5, 6, 7],
    "descent_iterations": [1, 2, 3, 4],
    "refine_iterations": [0, 1, 2, 3, 5],
    "refine_alpha": [10.0, 20.0, 30.0, 40.0],
    "refine_gamma": [0.0, 5.0, 10.0, 20.0],
    "refine_delta": [1.0, 2.0, 5.0, 10.0],
    "mean_normalization": [False, True],
    "spatial_propagation": [True],
    "coarsest_scale": [-1, 4, 5, 6],
}


# The same for balanced: full-resolution DIS with sparse patches and little refinement.
LOCAL_BALANCED_SPACE = {
    "finest_scale": [0],
    "patch_size": [6, 8, 10],
    "patch_stride": [4, 5, 6, 7],
    "descent_iterations": [2, 3, 4, 6],
    "refine_iterations": [0, 1, 2, 3],
    "refine_alpha": [5.0, 10.0, 20.0, 40.0],
    "refine_gamma": [0.0, 5.0, 10.0, 20.0],
    "refine_delta": [1.0, 2.0, 5.0, 10.0],
    "mean_normalization": [False, True],
    "spatial_propagation": [True],
    "coarsest_scale": [-1, 4, 5, 6],
}


def _sample(rng: random.Random, preset: str, local: bool = False) -> dict[str, Any]:
    if preset == "accurate":
        cfg: dict[str, Any] = {
            "estimator": "deepflow",
            "upscale": rng.choice([1.0, 1.25, 1.5, 1.75, 2.0]),
        }
        if rng.random() < 0.8:
            cfg["median"] = {
                "radius": rng.choice([3, 5, 7, 9]),
                "sigma": rng.choice([5.0, 10.0, 20.0]),
            }
        return cfg
    local_space = LOCAL_BALANCED_SPACE if preset == "balanced" else LOCAL_FAST_SPACE
    space = dict(local_space if local else DIS_SPACE)
    if (
        preset == "fast" and not local
    ):  # finest scale 0 is far too slow; spend the trials near DIS fast
        space["finest_scale"] = [1, 2, 2]
        space["descent_iterations"] = [1, 2, 3, 4, 6, 8, 12, 16]
    if preset == "balanced" and not local:
        space["finest_scale"] = [0, 1, 1]
    knobs = {k: rng.choice(v) for k, v in space.items()}
    while knobs["patch_stride"] >= knobs["patch_size"]:
        knobs["patch_stride"] = rng.choice(space["patch_stride"])
    cfg = {"estimator": "dis", "dis": {"preset": "medium", **knobs}}
    scale = rng.choice(REFINE_SPACE["refine_scale"] if preset == "balanced" else [None, None, 0.5])
    if scale is not None:
        cfg["refine_scale"] = scale
        cfg["refinement"] = {
            k: rng.choice(v) for k, v in REFINE_SPACE.items() if k != "refine_scale"
        }
    return cfg


def time_ratio(
    fn: Any, base: Any, pairs: list[evaluate.Pair], reps: int
) -> tuple[float, float, float]:
    """Median over pairs of median(t_fn) / median(t_base); calls alternate ABBA."""
    ratios, tf, tb = [], [], []
    for p in pairs:
        a, b = p.frame0, p.frame1
        fn(a, b)
        base(a, b)
        x: list[float] = []
        y: list[float] = []
        for r in range(reps):
            order = [(fn, x), (base, y)] if r % 2 == 0 else [(base, y), (fn, x)]
            for f, acc in order:
                t0 = time.perf_counter()
                f(a, b)
                acc.append(time.perf_counter() - t0)
        ratios.append(statistics.median(x) / statistics.median(y))
        tf.append(statistics.median(x))
        tb.append(statistics.median(y))
    return statistics.median(ratios), 1000 * statistics.median(tf), 1000 * statistics.median(tb)


def score(cfg: dict[str, Any], pairs: list[evaluate.Pair]) -> list[float]:
    return [evaluate.score(presets.pipeline(p.frame0, p.frame1, **cfg), p.truth).epe for p in pairs]


def accurate_grid(pairs: list[evaluate.Pair], timing_pairs: list[evaluate.Pair], out: Path) -> None:
    """Every (upscale, weighted median) combination; DeepFlow runs once per upscale.

    Resumable: combinations already in ``out`` are skipped. The thresholded medians
    (an outlier filter) were added after the first pass showed the plain median
    hurting the synthetic rotation and affine pairs.
    """
    from flowdir.estimators import refine

    medians: list[dict[str, Any] | None] = [None]
    medians += [{"radius": r, "sigma": s} for r in (3, 5, 7, 9) for s in (5.0, 10.0, 20.0)]
    medians += [{"radius": r, "sigma": 10.0, "threshold": t}
                for r in (5, 7, 9) for t in (0.1, 0.2, 0.3, 0.5)]  # fmt: skip
    lines = out.read_text().splitlines() if out.exists() else []
    done = [json.loads(line)["config"] for line in lines]
    with out.open("a") as f:
        for up in (1.0, 1.25, 1.5, 1.75, 2.0):
            base_cfg = {"estimator": "deepflow", "upscale": up}
            todo = [
                m
                for m in medians
                if (base_cfg if m is None else {**base_cfg, "median": m}) not in done
                and (up >= 1.5 or m is None or "threshold" not in m)  # thresholds: ≥ 1.5 only
            ]
            if not todo:
                continue
            flows = [presets.pipeline(p.frame0, p.frame1, **base_cfg) for p in pairs]
            for med in todo:
                cfg = dict(base_cfg) if med is None else {**base_cfg, "median": med}
                per = [
                    evaluate.score(
                        fl if med is None else refine.weighted_median(p.frame0, fl, **med), p.truth
                    ).epe
                    for fl, p in zip(flows, pairs, strict=True)
                ]
                ratio, ms, base_ms = time_ratio(
                    lambda a, b, c=cfg: presets.pipeline(a, b, **c), deepflow, timing_pairs, 1
                )
                row = {"config": cfg, "epe": float(np.mean(per)), "per_sequence": dict(zip(
                    [p.name for p in pairs], per, strict=True)), "ratio": ratio, "ms": ms,
                    "baseline_ms": base_ms, "baseline": "deepflow"}  # fmt: skip
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(f"{row['epe']:.3f} px  ×{ratio:.2f} deepflow  {json.dumps(cfg)}", flush=True)


def horn_schunck_grid(pairs: list[evaluate.Pair], out: Path) -> None:
    """A small grid over Horn–Schunck's defaults (EPE and ms per pair; no time budget)."""
    import itertools

    from flowdir.estimators.horn_schunck import horn_schunck

    grid = {
        "alpha": [0.005, 0.01, 0.02, 0.03, 0.04],
        "presmooth": [0.5, 1.0],
        "iterations": [30, 60],
        "downscale": [0.5, 0.7],
    }
    lines = out.read_text().splitlines() if out.exists() else []
    done = [json.loads(line)["config"] for line in lines]
    with out.open("a") as f:
        for values in itertools.product(*grid.values()):
            cfg = dict(zip(grid, values, strict=True))
            if cfg in done:  # resume an interrupted or extended grid
                continue
            per, ts = [], []
            for p in pairs:
                t0 = time.perf_counter()
                fl = horn_schunck(p.frame0, p.frame1, **cfg)
                ts.append(time.perf_counter() - t0)
                per.append(evaluate.score(fl, p.truth).epe)
            names = [p.name for p in pairs]
            row = {"config": cfg, "epe": float(np.mean(per)), "ms": 1000 * statistics.median(ts),
                   "per_sequence": dict(zip(names, per, strict=True))}  # fmt: skip
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(f"{row['epe']:.3f} px  {row['ms']:.0f} ms  {json.dumps(cfg)}", flush=True)


def search(args: argparse.Namespace) -> None:
    root = evaluate.find_middlebury(args.data)
    if root is None:
        sys.exit("Middlebury data not found: pass --data DIR")
    pairs = evaluate.load_middlebury(root)
    timing_pairs = pairs[:: max(1, len(pairs) // args.timing_pairs)][: args.timing_pairs]
    _epe, baseline, _budget = TARGETS.get(args.preset, (0, "dis-fast", 0))
    base = BASELINES[baseline]
    rng = random.Random(args.seed)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.preset == "accurate":
        accurate_grid(pairs, timing_pairs, out)
        return
    if args.preset == "horn-schunck":
        horn_schunck_grid(pairs, out)
        return
    seen = set()
    with out.open("a") as f:
        for _ in range(args.trials):
            cfg = _sample(rng, args.preset, args.space == "local")
            key = json.dumps(cfg, sort_keys=True)
            if key in seen:
                continue
            seen.add(key)
            per = score(cfg, pairs)
            ratio, ms, base_ms = time_ratio(
                lambda a, b, c=cfg: presets.pipeline(a, b, **c), base, timing_pairs, args.reps
            )
            row = {"config": cfg, "epe": float(np.mean(per)), "per_sequence": dict(zip(
                [p.name for p in pairs], per, strict=True)), "ratio": ratio, "ms": ms,
                "baseline_ms": base_ms, "baseline": baseline}  # fmt: skip
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(f"{row['epe']:.3f} px  ×{ratio:.2f} {baseline}  {key}", flush=True)


def report(args: argparse.Namespace) -> None:
    rows = [json.loads(line) for line in Path(args.results).read_text().splitlines() if line]
    target, baseline, budget = TARGETS[args.preset]
    rows.sort(key=lambda r: r["ratio"])
    print(f"{len(rows)} trials; target ≤ {target} px within ×{budget:.2f} {baseline}\n")
    print("speed/accuracy front:")
    best = float("inf")
    for r in rows:
        if r["epe"] < best:
            best = r["epe"]
            print(f"  {r['epe']:.3f} px  ×{r['ratio']:.2f}  {json.dumps(r['config'])}")
    ok = [r for r in rows if r["ratio"] <= budget]
    if not ok:
        print("\nno trial within the time budget")
        return
    chosen = min(ok, key=lambda r: r["epe"])
    print(f"\nbest within budget: {chosen['epe']:.3f} px ×{chosen['ratio']:.2f}")
    print(f"  {json.dumps(chosen['config'])}")
    print("\nleave one sequence out (choose on 7, test on the 8th):")
    names = list(chosen["per_sequence"])
    held = []
    for n in names:
        pick = min(ok, key=lambda r: np.mean([v for k, v in r["per_sequence"].items() if k != n]))
        held.append(pick["per_sequence"][n])
        same = "same" if pick["config"] == chosen["config"] else "other"
        print(f"  {n:12s} held-out EPE {pick['per_sequence'][n]:.3f} "
              f"(chosen-on-all {chosen['per_sequence'][n]:.3f}, {same} configuration)")  # fmt: skip
    print(f"  mean held-out EPE {np.mean(held):.3f} vs {chosen['epe']:.3f} chosen on all")


def _dis(**knobs: Any) -> dict[str, Any]:
    return {"estimator": "dis", "dis": knobs}


_HALF = {"refine_scale": 0.5, "refinement": {"iterations": 1}}
_M0 = {"preset": "medium", "finest_scale": 0, "patch_stride": 4, "descent_iterations": 3}
_F1 = {"preset": "fast", "finest_scale": 1, "refine_iterations": 0}
#: The last step: hand-written candidates near each search's front (simplified: only
#: the knobs that matter, mean normalisation on), timed on all pairs.
FINAL_CANDIDATES: dict[str, dict[str, dict[str, Any]]] = {
    "fast": {
        "half-res, stride 4, 1 descent step": _dis(**_F1, descent_iterations=2),
        "half-res, stride 5, 1 descent step": _dis(**_F1, patch_stride=5, descent_iterations=2),
        "half-res, patch 6, stride 4": _dis(**_F1, patch_size=6, descent_iterations=2),
        "half-res, stride 5, + half-res refinement": {
            **_dis(**_F1, patch_stride=5, descent_iterations=2), **_HALF},
        "half-res, stride 5, 2 refinement steps in DIS": _dis(
            **{**_F1, "refine_iterations": 2}, patch_stride=5, descent_iterations=2),
        # Last: half-resolution copies by cv2.pyrDown, whose Gaussian is the anti-alias
        # filter DIS's own half-resolution level (a box filter) lacks. A Gaussian before
        # DIS's level (σ 0.6 / 0.8 / 1.0 px) gave 0.572 / 0.528 / 0.522 px, at more cost.
        "pyrDown half-res copy, stride 4, 1 descent step": {
            "half_resolution": True, **_dis(**{**_F1, "finest_scale": 0}, descent_iterations=2)},
    },
    "balanced": {
        "full-res, refine 2 in DIS": _dis(**_M0, refine_iterations=2),
        "full-res, patch 6, refine 2 in DIS": _dis(**_M0, patch_size=6, refine_iterations=2),
        "full-res, refine 1 in DIS": _dis(**_M0, refine_iterations=1),
        "full-res, patch 6, + half-res refinement": {
            **_dis(**_M0, patch_size=6, refine_iterations=0), **_HALF},
        "full-res, patch 8, + half-res refinement": {
            **_dis(**_M0, refine_iterations=0), **_HALF},
        "full-res, patch 6, refine 1 in DIS + half-res": {
            **_dis(**_M0, patch_size=6, refine_iterations=1), **_HALF},
        # A Gaussian pre-filter (σ 0.8 / 1.0 px) before this one gave 0.404 / 0.379 px, by
        # Urban3 alone: worse on 7 of the 8 sequences (up to +39%) and on the synthetic
        # suite. Last: fast's anti-aliased half-resolution flow as the start of DIS on the
        # full-resolution level alone (coarse levels from a Gaussian, not a box, pyramid).
        "fast, then DIS on level 0 from it, patch 6, + half-res refinement": {
            "initial": {k: v for k, v in presets.PRESETS["fast"].config.items() if k != "small"},
            **_dis(**_M0, patch_size=6, refine_iterations=0, coarsest_scale=0), **_HALF},
    },
    "accurate": {
        **{
            f"DeepFlow ×{up}" + ("" if med is None else ", median r9 > 0.5 px"): {
                "estimator": "deepflow", "upscale": up, **({} if med is None else {"median": med})}
            for up in (1.25, 1.35, 1.4, 1.5, 1.75)
            for med in (None, {"radius": 9, "sigma": 10.0, "threshold": 0.5})
        },
        # Last: pixels whose high-pass warping residual is above 2× its median do not
        # vote in the median (a plateau: 1.5×–3× within 0.0005 px; plain intensities
        # instead of high-pass ones broke under the lighting ramp).
        **{
            f"DeepFlow ×{up}, median r9 > 0.5 px of trusted pixels": {
                "estimator": "deepflow", "upscale": up,
                "median": {"radius": 9, "sigma": 10.0, "threshold": 0.5, "trust": 2.0}}
            for up in (1.35, 1.4, 1.45)
        },
    },
}  # fmt: skip


def final(args: argparse.Namespace) -> None:
    """The final candidates: EPE (plain and under a lighting ramp) and time on all pairs."""
    root = evaluate.find_middlebury(args.data)
    if root is None:
        sys.exit("Middlebury data not found: pass --data DIR")
    pairs = evaluate.load_middlebury(root)
    lit = [_lit(p) for p in pairs]
    _epe, baseline, budget = TARGETS[args.preset]
    base = BASELINES[baseline]
    timing = pairs if args.preset != "accurate" else pairs[::4]
    print(f"{args.preset}: budget ×{budget:.2f} {baseline}\n")
    print(f"{'candidate':48s} {'EPE':>6s} {'lit':>6s} {'time':>7s}")
    for name, cfg in FINAL_CANDIDATES[args.preset].items():
        if args.match not in name:
            continue
        e = np.mean(score(cfg, pairs))
        e_lit = np.mean([
            evaluate.score(presets.pipeline(p.frame0, _as_uint8(p.frame1), **cfg), p.truth).epe
            for p in lit
        ])  # fmt: skip
        ratio, _ms, _bms = time_ratio(
            lambda a, b, c=cfg: presets.pipeline(a, b, **c), base, timing, args.reps
        )
        print(f"{name:48s} {e:6.3f} {e_lit:6.3f} ×{ratio:6.2f}   {json.dumps(cfg)}", flush=True)


def _as_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _lit(pair: evaluate.Pair) -> evaluate.Pair:
    """frame1 under a horizontal illumination ramp (×0.85 … ×1.2): real scenes do this."""
    f1 = np.asarray(pair.frame1, np.float64)
    ramp = np.linspace(0.85, 1.2, f1.shape[1])[None, :]
    return evaluate.Pair(pair.name, pair.frame0, f1 * ramp, pair.truth, pair.dataset)


def check(args: argparse.Namespace) -> None:
    """A configuration (or preset) against the raw baselines on data it was not tuned on."""
    from flowdir.estimators import estimate

    root = evaluate.find_middlebury(args.data)
    mb = evaluate.load_middlebury(root) if root is not None else []
    sets = {"middlebury": mb, "middlebury, lit": [_lit(p) for p in mb],
            "synthetic": evaluate.synthetic_suite((240, 320)),
            "synthetic, lit": [_lit(p) for p in evaluate.synthetic_suite((240, 320))]}  # fmt: skip
    methods = args.methods.split(",")
    print("mean EPE (px); 'lit': frame1 under an illumination ramp ×0.85…×1.2\n")
    print(f"{'method':14s}" + "".join(f"{k:>18s}" for k in sets))
    for m in methods:
        cells = []
        for ps in sets.values():
            e = [evaluate.score(estimate(p.frame0, p.frame1, method=m), p.truth).epe for p in ps]
            cells.append(f"{np.mean(e):18.3f}" if e else f"{'—':>18s}")
        print(f"{m:14s}" + "".join(cells), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("search", help="random search; appends JSON lines")
    s.add_argument("preset", choices=[*TARGETS, "horn-schunck"])
    s.add_argument("--trials", type=int, default=200)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True)
    s.add_argument("--data", default=None, help="Middlebury folder (default: found automatically)")
    s.add_argument("--timing-pairs", type=int, default=4)
    s.add_argument("--reps", type=int, default=3)
    s.add_argument("--space", choices=["wide", "local"], default="wide",
                   help="local: a dense second pass near the budget")  # fmt: skip
    r = sub.add_parser("report", help="front, best within budget, leave-one-out")
    r.add_argument("results")
    r.add_argument("--preset", choices=list(TARGETS), required=True)
    c = sub.add_parser(
        "check", help="methods on Middlebury/synthetic, with and without lighting change"
    )
    c.add_argument("--methods", default="fast,balanced,accurate,dis-fast,dis-medium,deepflow")
    c.add_argument("--data", default=None)
    fi = sub.add_parser("final", help="time and score the final hand-written candidates")
    fi.add_argument("preset", choices=list(TARGETS))
    fi.add_argument("--reps", type=int, default=3)
    fi.add_argument("--data", default=None)
    fi.add_argument("--match", default="", help="only candidates whose name contains this")
    args = ap.parse_args()
    {"search": search, "report": report, "check": check, "final": final}[args.cmd](args)


if __name__ == "__main__":
    main()
