"""The grasp and the servo of the harvest, judged apart from the order of a whole tree.

On a whole tree every apple starts from where the last one left the arm, so any change of timing
reshuffles the rest of the tree and its outcomes. Here each seeded tree keeps one apple (its
branches, spurs and leaves stay), and the apple's radius is drawn uniformly over a range, so that
the large and small apples an orchard brings are tried as often as the common ones. Each tree is
harvested from the scan pose, and the outcome of its apple is counted by 5 mm band of true radius.

    python examples/one_apple_trees.py --trees 200 --workers 2
    python examples/one_apple_trees.py --trees 50 --radius-mm 45 55 --config my.toml

Every row is also written as one JSON line (``--out``), so that two runs can be compared tree by tree.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

BAND_MM = 5.0


def one_apple_tree(seed: int, radius_mm: tuple[float, float], config: str | None) -> dict | None:
    """Harvest the one-apple tree of ``seed``, its apple's radius drawn over ``radius_mm`` (its stem's end kept where
    it is): the apple's row, or None when the seed's tree has no apple in view."""
    from fruitservo.config import load_config
    from fruitservo.harvest.run import harvest, harvest_config, tree_for
    from fruitservo.robot.arm import load_arm

    cfg = harvest_config(load_config(config))
    tree = tree_for(cfg, seed, n_apples=1)
    if not tree.apples:
        return None
    apple = tree.apples[0]
    radius_m = float(np.random.default_rng([seed, 77]).uniform(*radius_mm)) / 1000.0
    centre = np.array(apple.spec.stem_top_m) - [0.0, 0.0, apple.spec.stem_m + radius_m]
    spec = dataclasses.replace(apple.spec, radius_m=radius_m, centre_m=tuple(float(x) for x in centre))
    tree = dataclasses.replace(tree, apples=(dataclasses.replace(apple, spec=spec),),
                               layout=dataclasses.replace(tree.layout, apples=(spec,)))
    result = harvest(load_arm("jaka_zu3"), cfg, tree)
    record = result.records[0]
    return {"seed": seed, "radius_mm": round(radius_m * 1000.0, 1), "reachable": result.reachable[0],
            "outcome": str(record.outcome), "reason": record.reason, "collisions": len(result.collisions),
            "peak_contact_n": result.peak_force_n[0], "bruised": result.peak_force_n[0] > cfg.harvest.bruise_force_n}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", type=int, default=20, help="seeds 0 .. TREES-1")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--radius-mm", type=float, nargs=2, default=(30.0, 55.0), metavar=("LO", "HI"))
    parser.add_argument("--config", help="TOML file overriding the defaults")
    parser.add_argument("--out", help="write each tree's row here as a JSON line")
    args = parser.parse_args(argv)
    if not 0 < args.radius_mm[0] < args.radius_mm[1]:
        parser.error(f"--radius-mm {args.radius_mm[0]:g} {args.radius_mm[1]:g}: 0 < LO < HI")
    seeds = range(args.trees)
    jobs = ([tuple(args.radius_mm)] * len(seeds), [args.config] * len(seeds))
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        rows = [r for r in pool.map(one_apple_tree, seeds, *jobs) if r is not None]
    if args.out:
        Path(args.out).write_text("".join(json.dumps(r) + "\n" for r in rows))
    reachable = [r for r in rows if r["reachable"]]
    bands: dict[float, collections.Counter] = collections.defaultdict(collections.Counter)
    for r in reachable:
        bands[args.radius_mm[0] + BAND_MM * ((r["radius_mm"] - args.radius_mm[0]) // BAND_MM)][r["outcome"]] += 1
    picked = sum(r["outcome"] == "picked" for r in reachable)
    print(f"{len(rows)} one-apple trees, {len(reachable)} apples reachable, {picked} in the bin "
          f"({100.0 * picked / max(1, len(reachable)):.1f} % of the reachable)")
    print("outcomes of the reachable: " + ", ".join(f"{k} {v}" for k, v in
                                                     collections.Counter(r["outcome"] for r in reachable).most_common()))
    for lo in sorted(bands):
        counts = bands[lo]
        print(f"  {lo:.0f}-{lo + BAND_MM:.0f} mm: {counts['picked']} of {sum(counts.values())} in the bin; "
              + ", ".join(f"{k} {v}" for k, v in counts.most_common() if k != "picked"))
    print(f"collisions {sum(r['collisions'] for r in rows)}; apples over the bruise threshold "
          f"{sum(r['bruised'] for r in rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
