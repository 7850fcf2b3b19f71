"""The map-quality table (docs/mapper.md, "Map quality"; README): method x localization x
scenario over seeds, with the sensorless and shoebox baselines, measured in one run.

One mission per scenario and seed (the default configuration); the sweeps and moves do not
depend on the map method or the localization, so every combination is the same run's data
mapped and localized again (as the tests do, tests/mission_support.py). Prints per
combination the mean over the seeds of: score, wall accuracy and completeness (the score's
parts, with the mean distance), agreement, pose error mean/max, the same score with true
poses and the drift cost (true-pose score - score: mean and worst seed), and per scenario the baselines.

    .venv/bin/python bench/bench_quality.py [--seeds 1,2,3,4,5] [--scenarios arena,paper-fig3]
                                            [--picture PNG]

``--picture``: the methods side by side (paper, grid, arcs; corrected localization) on the
first scenario and seed, each drawn by mapper/render.py with its score in the caption.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from emulators.world.scenario import load_scenario
from mapper.quality import baselines, quality
from mission_support import quality_truth, relocalize, remap, run_scenario

METHODS = ("grid", "paper", "arcs")
LOCALIZATIONS = ("corrected", "paper", "matched")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--scenarios", default="arena,paper-fig3")
    ap.add_argument("--picture", default=None, metavar="PNG", help="write the methods side by side here")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    t0 = time.perf_counter()
    rows: dict[tuple[str, str, str], list[dict[str, float]]] = {}
    base: dict[str, list[dict[str, float]]] = {}
    for name in args.scenarios.split(","):
        sc = load_scenario(name)
        for seed in seeds:
            run = run_scenario(sc, seed=seed)
            qt = quality_truth(run)
            true = run.evaluation.true_poses
            b = baselines(qt, [(p.x_cm, p.y_cm) for p in true])
            base.setdefault(name, []).append({k: v["score"] for k, v in b.items()})
            if args.picture and seed == seeds[0] and name == args.scenarios.split(",")[0]:
                side_by_side(args.picture, run, qt, f"{name}, seed {seed}")
            for loc in LOCALIZATIONS:
                poses = relocalize(run, loc)
                err = [math.hypot(p.x_cm - t.x_cm, p.y_cm - t.y_cm) for p, t in zip(poses, true)]
                for method in METHODS:
                    q = quality(qt, *_layers(remap(run, method, poses)))
                    qi = quality(qt, *_layers(remap(run, method, true))) if loc == "corrected" else None
                    rows.setdefault((name, method, loc), []).append(
                        {
                            "score": q["score"],
                            "acc": q["wall_accuracy"]["value"],
                            "acc_cm": q["wall_accuracy"]["mean_cm"],
                            "comp": q["wall_completeness"]["value"],
                            "comp_cm": q["wall_completeness"]["mean_cm"],
                            "agr": q["agreement"]["value"],
                            "pose_mean": float(np.mean(err)),
                            "pose_max": float(np.max(err)),
                            "true": qi["score"] if qi else float("nan"),
                        }
                    )
            print(f"# {name} seed {seed} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    print(f"seeds {args.seeds}; means over the seeds (min..max of the score)")
    print(
        "| scenario | method | localization | score | accuracy (mean cm) | completeness (mean cm) | agreement "
        "| pose err mean / max cm | true-pose score | drift cost mean / worst seed |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (name, method, loc), rs in rows.items():
        m = {k: float(np.mean([r[k] for r in rs])) for k in rs[0]}
        lo, hi = min(r["score"] for r in rs), max(r["score"] for r in rs)
        ref = rows[(name, method, "corrected")]  # the true-pose scores, per seed
        drift = [t["true"] - r["score"] for t, r in zip(ref, rs)]
        true = f"{m['true']:.3f}" if loc == "corrected" else "-"
        print(
            f"| {name} | {method} | {loc} | {m['score']:.3f} ({lo:.2f}..{hi:.2f}) | {m['acc']:.2f} ({m['acc_cm']:.1f}) "
            f"| {m['comp']:.2f} ({m['comp_cm']:.1f}) | {m['agr']:.2f} | {m['pose_mean']:.1f} / {m['pose_max']:.1f} "
            f"| {true} | {np.mean(drift):.3f} / {max(drift):.3f} |"
        )
    print()
    print("| scenario | " + " | ".join(base[next(iter(base))][0]) + " |")
    print("|---|" + "---|" * len(base[next(iter(base))][0]))
    for name, bs in base.items():
        print(f"| {name} | " + " | ".join(f"{np.mean([b[k] for b in bs]):.3f}" for k in bs[0]) + " |")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


def _layers(builder):
    return builder.occupied(), builder.free()


def side_by_side(path: str, run, qt, title: str) -> None:
    """paper | grid | arcs at the run's (corrected) poses, each rendered as map.png is, captioned."""
    import tempfile

    from PIL import Image, ImageDraw

    from mapper.render import render

    tiles = []
    with tempfile.TemporaryDirectory() as tmp:
        for method in METHODS[1::-1] + METHODS[2:]:  # paper, grid, arcs
            b = remap(run, method, run.est_poses)
            q = quality(qt, b.occupied(), b.free())
            png = Path(tmp) / f"{method}.png"
            prob = b.probability() if method == "grid" else None
            render(
                png,
                b.canvas,
                b.occupied(),
                b.free(),
                run.est_poses,
                run.evaluation.true_poses,
                truth_walls=run.evaluation.truth_walls,
                probability=prob,
                target_px=520,
            )
            tile = Image.open(png).convert("RGB")
            cap = Image.new("RGB", (tile.width, 28), "white")
            ImageDraw.Draw(cap).text((6, 8), f"{method}: score {q['score']:.2f} ({title})", fill="black")
            both = Image.new("RGB", (tile.width, tile.height + 28), "white")
            both.paste(cap, (0, 0))
            both.paste(tile, (0, 28))
            tiles.append(both)
    out = Image.new("RGB", (sum(t.width for t in tiles) + 8 * (len(tiles) - 1), max(t.height for t in tiles)), "white")
    x = 0
    for t in tiles:
        out.paste(t, (x, 0))
        x += t.width + 8
    out.save(path, optimize=True)
    print(f"# wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())
