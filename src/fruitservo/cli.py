"""``fruitservo`` command line: config, demo, bench, train-detector."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fruitservo.config import (
    FIT_METHODS, METHODS, ConfigError, FruitservoConfig, PerceptionParams, describe, from_dict, load_config, read_overrides, to_dict,
)
from fruitservo.experiments.campaign import TREE  # the harvest of whole trees (the module needs no Pinocchio)
from fruitservo.robot import DEFAULT_ARM

if TYPE_CHECKING:
    from fruitservo.calibration import Board
    from fruitservo.experiments.reach_audit import OutcomeAudit
    from fruitservo.metrics import TrialSummary
    from fruitservo.perception.detect import Detector
    from fruitservo.perception.pipeline import BoxFit


# the names of sim.scenarios.SIM_SCENARIOS, kept here so that the CLI starts without Pinocchio
SCENARIOS = ("paper-nonsingular", "paper-singular", "disturbed", "orchard", "wide")


def _config_with_method(path: str | None, method: str | None, detector: str | None = None) -> FruitservoConfig:
    cfg = load_config(path)
    if method:
        cfg = from_dict({"control": {"method": method}}, cfg)
    return from_dict({"perception": {"detector": detector}}, cfg) if detector else cfg


def cmd_config_show(args: argparse.Namespace) -> int:
    """Print every resolved parameter with its unit and meaning."""
    cfg = load_config(args.config)
    if args.toml:
        import tomli_w

        sys.stdout.write(tomli_w.dumps(to_dict(cfg)))
        return 0
    width = max(len(key) for key, _, _ in describe(cfg))
    for key, value, doc in describe(cfg):
        shown = list(value) if isinstance(value, tuple) else value
        print(f"{key:<{width}}  {shown!s:<24}  {doc}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The paper-nonsingular pick on the point engine, one method."""
    from fruitservo.metrics import summarize
    from fruitservo.robot.arm import load_arm
    from fruitservo.runs import pick_trial
    from fruitservo.sim.scenarios import paper_nonsingular

    cfg = _config_with_method(args.config, args.method)
    arm = load_arm(args.arm)
    scenario = paper_nonsingular(arm, cfg)
    record = pick_trial(arm, cfg, scenario)
    summary = summarize(record, cfg)
    if args.plot:
        from fruitservo.plots import plot_trial

        plot_trial(record, args.plot, f"{scenario.name}, {cfg.control.method}")
    if args.json:
        print(json.dumps({"scenario": scenario.name, "method": cfg.control.method, **summary.as_dict()}, indent=2))
    else:
        _print_summary(f"scenario {scenario.name}, method {cfg.control.method}, arm {arm.name}", summary)
        if args.plot:
            print(f"figure written to {args.plot}")
    return 0 if summary.success else 1


def _print_summary(title: str, s: TrialSummary) -> None:
    print(f"{title}: {s.status} ({s.detail})")
    print(f"motion time {s.motion_time_s:.2f} s = alignment {s.alignment_time_s:.2f} s + approach {s.approach_time_s:.2f} s")
    print(f"final fruit position in the camera frame ({s.final_x_mm:.2f}, {s.final_y_mm:.2f}, {s.final_z_mm:.2f}) mm, "
          f"error {s.error_mm:.2f} mm (x {s.error_x_mm:+.2f}, y {s.error_y_mm:+.2f}, z {s.error_z_mm:+.2f})")
    print(f"orientation drift RPY ({s.drift_roll_rad:.4f}, {s.drift_pitch_rad:.4f}, {s.drift_yaw_rad:.4f}) rad")
    print(f"peak joint speed {s.peak_joint_speed_rad_s:.3f} rad/s, acceleration {s.peak_joint_accel_rad_s2:.2f} rad/s^2, "
          f"jerk {s.peak_joint_jerk_rad_s3:.1f} rad/s^3; peak camera speed {s.peak_camera_speed_m_s:.3f} m/s; "
          f"smallest singular value {s.min_sigma:.3f}")
    print(f"fruit radius {s.radius_est_mm:.2f} mm (sigma {s.radius_sigma_mm:.2f} mm)")


def cmd_sim(args: argparse.Namespace) -> int:
    """One MuJoCo pick on rendered images, written to a run folder."""
    from fruitservo.robot.arm import load_arm
    from fruitservo.runs import run_sim

    cfg = _config_with_method(args.config, args.method, args.detector)
    out = Path(args.out or f"runs/{args.scenario}-{cfg.control.method}-seed{args.seed}")
    run = run_sim(load_arm(args.arm), cfg, args.scenario, args.seed, out, args.video, progress=not args.json)
    if args.json:
        print(json.dumps({"scenario": args.scenario, "method": cfg.control.method, "seed": args.seed,
                          "out": str(out), **run.summary.as_dict()}, indent=2))
    else:
        _print_summary(f"scenario {args.scenario}, method {cfg.control.method}, seed {args.seed}", run.summary)
        print(f"run folder: {out}")
    return 0 if run.summary.success else 1


def cmd_harvest(args: argparse.Namespace) -> int:
    """Harvest seeded trees in MuJoCo: a run folder per tree, the figures of all of them printed."""
    from concurrent.futures import ProcessPoolExecutor

    from fruitservo.harvest.run import run_tree

    overrides = _overrides(args.config)
    out = Path(args.out or f"runs/harvest-{args.scenario}-seed{args.seed}")
    seeds = list(range(args.seed, args.seed + args.trees))
    folders = [out if args.trees == 1 else out / f"tree-seed{s}" for s in seeds]
    method = _method(args.method, overrides, "fast")
    jobs = [(args.arm, overrides, method, s, str(f), args.video) for s, f in zip(seeds, folders)]
    if args.workers > 1 and len(jobs) > 1:
        # one process per tree: its planner's random numbers are its own, so a tree repeats whatever ran before it
        with ProcessPoolExecutor(args.workers, max_tasks_per_child=1) as pool:
            summaries = list(pool.map(run_tree, *zip(*jobs)))
    else:
        summaries = [run_tree(*job) for job in jobs]
    for s, folder in zip(summaries, folders):
        counts = ", ".join(f"{k} {v}" for k, v in s["outcomes"].items() if v)
        print(f"tree seed {s['seed']}: {s['apples']} apples, {s['reachable']} reachable; {counts}; in the bin "
              f"{100 * s['picked_share_of_reachable']:.0f} % of the reachable; median cycle {s['median_cycle_s']:.2f} s; "
              f"collisions {s['collisions']}; bruised {s['bruised']}  ({folder})")
    _print_harvest_totals(summaries)
    return 0


def _print_harvest_totals(summaries: list[dict]) -> None:
    import numpy as np

    from fruitservo.harvest.report import CYCLE_PHASES

    apples, reachable = sum(s["apples"] for s in summaries), sum(s["reachable"] for s in summaries)
    picked = sum(s["outcomes"]["picked"] for s in summaries)
    totals = {k: sum(s["outcomes"][k] for s in summaries) for k in summaries[0]["outcomes"]}
    cycles = [s["median_cycle_s"] for s in summaries if s["median_cycle_s"] == s["median_cycle_s"]]
    print(f"{len(summaries)} tree(s): {apples} apples, {reachable} reachable, {picked} in the bin "
          f"({100 * picked / max(reachable, 1):.1f} % of the reachable); outcomes "
          + ", ".join(f"{k} {v}" for k, v in totals.items()))
    if cycles:
        phases = ", ".join(f"{p.value} {np.median([s['median_phase_s'][p.value] for s in summaries if s['outcomes']['picked']]):.2f}"
                           for p in CYCLE_PHASES)
        print(f"median over trees of the median cycle per picked apple {np.median(cycles):.2f} s ({phases} s)")
    print(f"collisions {sum(s['collisions'] for s in summaries)}; apples over the bruise threshold "
          f"({summaries[0]['bruise_threshold_n']:g} N) {sum(s['bruised'] for s in summaries)}")


def _print_tree_campaign(s: dict, method: str) -> None:
    """A tree campaign's totals (``experiments.campaign.summarize_tree_table``)."""
    c, share = s["cycle_s"], s["tree_share"]
    print(f"{s['trees']} trees harvested with {method}: {s['apples']} apples, {s['reachable']} reachable, "
          f"{s['outcomes'].get('picked', 0)} in the bin ({100 * s['picked_share_of_reachable']:.1f} % of the reachable"
          + (f"; per tree lowest {100 * share['min']:.0f} %, median {100 * share['median']:.0f} %" if share else "") + ")")
    print("outcomes " + ", ".join(f"{k} {v}" for k, v in s["outcomes"].items()))
    if c["picked"]:
        print(f"cycle per picked apple (leaving the previous one to releasing this one) over {c['picked']} apples: median "
              f"{c['median']:.2f} s, p95 {c['p95']:.2f}; phases (median over trees) "
              + ", ".join(f"{p} {v:.2f}" for p, v in s["median_phase_s"].items()) + " s")
    print(f"collisions {s['collisions']} (on {s['trees_with_collisions']} trees); apples over the bruise threshold "
          f"{s['bruised']} (on {s['trees_with_bruises']} trees)")


def _overrides(path: str | None) -> dict:
    """A TOML file's overrides as a plain dict (validated), for campaigns that ship them to workers."""
    return {} if path is None else read_overrides(path)  # bad values refused before any trial runs


def _method(given: str | None, overrides: dict, default: str) -> str:
    """The servo's method: ``--method``, else the config file's ``control.method``, else the command's default (a
    default that replaced the file's choice would run another method than the file asks for, silently)."""
    return given or overrides.get("control", {}).get("method") or default


def cmd_faults(args: argparse.Namespace) -> int:
    """The fault table: seeded picks with one fault each, through the pick loop and the safety layer."""
    from fruitservo.experiments.faults import FAULTS, passed, run_fault_table, summarize_faults, write_table

    faults = tuple(args.fault) if args.fault else tuple(FAULTS)
    unknown = [f for f in faults if f not in FAULTS]
    if unknown:
        raise ValueError(f"unknown fault {unknown[0]!r}: one of {', '.join(FAULTS)}")
    rows = run_fault_table(args.engine, args.trials, args.workers, faults, args.seed)
    out = Path(args.out or f"runs/faults-{args.engine}-seed{args.seed}")
    write_table(rows, out)
    print(f"fault table, {args.engine} engine, {args.trials} seeded trials per fault (wide picks, fault mid-move):")
    print(f"{'fault':34s} {'passed':>9s} {'at rest':>8s} {'reason (servo)':>15s} {'peak accel':>13s} {'crossings':>9s} "
          f"{'outside box':>11s} {'ended first':>11s}")
    for s in summarize_faults(rows):
        print(f"{s['fault']:34s} {s['passed']:4d}/{s['trials']:<4d} {s['at_rest']:8d} {s['reason_given']:9d} "
              f"({s['reason_by_servo']:3d}) {s['peak_accel_rad_s2']:7.3f} r/s^2 {s['limit_crossings']:9d} "
              f"{s['outside_box_mm']:8.2f} mm {s['ended_before_the_fault']:11d}")
    failed = [r for r in rows if not passed(r)]
    print("reason (servo): trials whose stop was the servo's own (target lost, sensor fault, limit) before the safety "
          "layer's; ended first: picks that had ended before the fault came (not counted, others drawn in their place)")
    print(f"rows and summary in {out}; {len(failed)} trials failed")
    return 0 if not failed else 1


def cmd_campaign(args: argparse.Namespace) -> int:
    """N seeded trials on local processes or a Dask cluster."""
    from fruitservo.experiments.campaign import CampaignSpec, run_campaign

    overrides = _overrides(args.config)
    if args.detector:
        overrides.setdefault("perception", {})["detector"] = args.detector
    method = _method(args.method, overrides, "fast" if args.scenario == TREE else "continuous")
    spec = CampaignSpec(args.scenario, method, args.trials, args.seed, args.engine, overrides, args.arm)
    out = Path(args.out or f"runs/campaign-{args.scenario}-{method}-{args.engine}-seed{args.seed}")
    result = run_campaign(spec, out, args.workers, args.scheduler)
    s = result.summary
    if args.scenario == TREE:
        _print_tree_campaign(s, method)
        print(f"{s['trials_run_now']} trees harvested now in {s['wall_time_s']:.1f} s ({s['workers']} workers); table "
              f"{result.table_path}" + ("; per-apple tables under its trees/" if not args.scheduler else ""))
        return 0
    print(f"{s['trials']} trials of {args.scenario} with {method} on the {args.engine} engine: "
          f"success {s['success_rate']:.1%}, statuses {s['statuses']}")
    e, t = s["error_mm"], s["motion_time_s"]
    print(f"error mean {e['mean']:.2f} mm, median {e['median']:.2f}, p95 {e['p95']:.2f}, max {e['max']:.2f}; "
          f"share under 4 mm {s['share_under_4mm']:.1%}")
    for axis in ("x", "y", "z"):
        a = s[f"error_{axis}_mm"]
        print(f"  {axis.upper()}: mean {a['mean']:+.2f}, max |.| {a['max_abs']:.2f}, variance {a['variance']:.2f} mm")
    print(f"motion time mean {t['mean']:.2f} s, median {t['median']:.2f}, p95 {t['p95']:.2f}, range {t['min']:.2f}-{t['max']:.2f}")
    if "peaks" in s:
        p = s["peaks"]
        print(f"largest over all trials: joint speed {p['peak_joint_speed_rad_s']:.2f} rad/s, acceleration "
              f"{p['peak_joint_accel_rad_s2']:.2f} rad/s^2, jerk {p['peak_joint_jerk_rad_s3']:.1f} rad/s^3, camera speed "
              f"{p['peak_camera_speed_m_s']:.3f} m/s")
    if "reachable" in s:
        r, d = s["reachable"], s["share_declared"]
        print(f"declared before moving: unreachable {d['unreachable']:.1%}, blocked {d['blocked']:.1%}; after moving: "
              f"out of reach once the fruit was measured {s['share_unreachable_after_moving']:.1%}, blocked once it was "
              f"measured {s['share_blocked_after_moving']:.1%}, stopped at a joint "
              f"limit {s['share_limit_after_moving']:.1%}")
        e = r["reached_error_mm"]
        print(f"reachable picks {r['picks']}: reached under 3 mm {r['share_reached_under_3mm']:.1%} "
              f"({r['share_of_attempted_reached_under_3mm']:.1%} of the {r['attempted']} not blocked); reached: error "
              f"median {e['median']:.2f} mm, p95 {e['p95']:.2f}, max {e['max']:.2f}, mean X {e['mean_x']:+.2f}, "
              f"mean Y {e['mean_y']:+.2f}")
        if "median_error_by_radius_mm" in r:
            print("median error by true radius: " + ", ".join(f"{k} {v:.2f}" for k, v in r["median_error_by_radius_mm"].items()))
    if "radius_error_mm" in s:
        r = s["radius_error_mm"]
        print(f"fruit radius error (R-hat - true) over the {r['picks']} reached picks: mean {r['mean']:+.2f} mm, "
              f"median |.| {r['median_abs']:.2f}, max |.| {r['max_abs']:.2f}")
    if "nearest_surface_mm" in s:
        n = s["nearest_surface_mm"]
        print(f"camera's nearest approach to the fruit's surface: {n['min']:.1f} mm (trial {n['trial_of_min']}); "
              f"picks in which it went inside the fruit: {n['picks_inside_fruit']}"
              + (f"; in which a link of the arm did: {s['picks_link_in_fruit']}" if "picks_link_in_fruit" in s else ""))
    print(f"{s['trials_run_now']} trials run now in {s['wall_time_s']:.1f} s ({s['workers']} workers); table {result.table_path}")
    return 0


def cmd_reach_audit(args: argparse.Namespace) -> int:
    """An independent search for goal poses of the picks a campaign declared unreachable."""
    from fruitservo.experiments.campaign import read_table
    from fruitservo.experiments.reach_audit import AUDIT_STARTS, audit_outcomes, audit_unreachable
    from fruitservo.robot.arm import load_arm

    folder = Path(args.folder)
    meta = json.loads((folder / "campaign.json").read_text())
    if meta["scenario"] == TREE:
        raise ValueError(f"{folder} is a tree campaign: reach-audit rebuilds single picks (each apple's outcome is in "
                         "its tree's harvest table)")
    cfg = from_dict(meta["config"])
    rows = [r | {"scenario": meta["scenario"]} for r in read_table(folder / "trials.csv")]
    if args.outcomes:
        return _print_outcome_audit(audit_outcomes(rows, load_arm(args.arm), cfg))
    result = audit_unreachable(rows, load_arm(args.arm), cfg, args.sample)
    print(f"{result.sampled} of {sum(r['status'] == 'unreachable' for r in rows)} picks declared unreachable searched "
          f"again (SciPy least squares, {1 + AUDIT_STARTS} starts x each plausible fruit size if refused before moving, "
          f"the true size if after): {result.found_reachable} found reachable"
          + (f" (seeds {', '.join(map(str, result.seeds_found))})" if result.seeds_found else ""))
    return 0 if result.found_reachable == 0 else 1


def _print_outcome_audit(result: OutcomeAudit) -> int:
    """``reach-audit --outcomes``: the table graded against the independent search."""
    from collections import Counter

    def listed(picks: tuple[tuple[int, str], ...]) -> str:
        by_status = Counter(status for _, status in picks)
        return ", ".join(f"{status} {n}" for status, n in sorted(by_status.items())) + (
            f" (trials {', '.join(str(t) for t, _ in picks)})" if picks else "none")

    print(f"{result.picks} picks; reachable by the independent search of the true fruit (or reached clear of it): "
          f"{result.reachable}; of those reached under 3 mm: {result.reached_under_3mm} "
          f"({result.share_reached_under_3mm:.1%})")
    print(f"not reached, though the true fruit's goal is reachable: {listed(result.failed_reachable)}")
    print(f"not reached, and no goal pose found for the true fruit either: {listed(result.failed_out_of_reach)}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """The same seeds for every method: table and box plots."""
    from fruitservo.experiments.compare import compare_methods, markdown_table

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for method in methods:
        if method not in METHODS:
            raise ConfigError("--methods", method, f"a comma-separated list of {', '.join(METHODS)}")
    out = Path(args.out or f"runs/compare-{args.scenario}-{args.engine}-seed{args.seed}")
    table = compare_methods(args.scenario, methods, args.trials, out, args.seed, args.engine, args.workers,
                            args.scheduler, _overrides(args.config), args.arm)
    print(markdown_table(table))
    print(f"box plots: {out / 'compare.png'}")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    """The paper's experiments with a report."""
    from fruitservo.experiments.paper import run_paper_experiments

    report = run_paper_experiments(Path(args.out), args.trials, args.workers, args.seed, args.arm)
    print(f"report written to {report}")
    return 0


def _eval_rendered(detector: Detector, fit: BoxFit, as_json: bool) -> int:
    """The fit on rendered views with known truth: unoccluded by depth, leaf-hidden, border-cut."""
    from fruitservo.config import CameraParams
    from fruitservo.sim.views import rendered_evaluation

    results = rendered_evaluation(CameraParams(), detector, fit)
    if as_json:
        print(json.dumps([None if r is None else dataclasses.asdict(r) for r in results], indent=1))
        return 0
    print(f"{'case':<12} {'z (mm)':>7} {'views':>5} {'centre err median (px)':>23} {'radius err median (%)':>22}")
    groups: dict[tuple[str, float], list] = {}
    for r in results:
        if r is not None:
            groups.setdefault((r.case, r.z_m), []).append(r)
    for (case, z), rows in groups.items():
        print(f"{case:<12} {z * 1000:7.0f} {len(rows):5d} {np.median([r.centre_px for r in rows]):23.2f} "
              f"{np.median([r.radius_rel for r in rows]) * 100:22.2f}")
    plain = [r.centre_px for r in results if r is not None and r.case == "unoccluded"]
    print(f"unoccluded: centre error median {np.median(plain):.3f} px over {len(plain)} views")
    print(f"{sum(r is None for r in results)} of {len(results)} views had no fit")
    return 0


def cmd_eval_perception(args: argparse.Namespace) -> int:
    """Detection mAP over all scores, the operating point, and the fit and the box against the labels."""
    from fruitservo.config import CameraParams
    from fruitservo.perception.evaluate import EVAL_MIN_SCORE, evaluate
    from fruitservo.perception.factory import make_box_fit, make_detector
    from fruitservo.perception.segment import PinholeIntrinsics

    params = PerceptionParams(detector=args.detector, model=args.model or "builtin", color_fallback=False,
                              score_threshold=args.score_threshold, class_id=args.class_id,
                              yolo_input_px=args.input_size, fit=args.fit)
    if args.rendered:
        cam = CameraParams()
        return _eval_rendered(make_detector(params), make_box_fit(params, PinholeIntrinsics(cam.f_px, cam.u0_px, cam.v0_px)),
                              args.json)
    if not (args.images and args.labels):
        raise ConfigError("eval-perception", None, "IMAGES_DIR LABELS_DIR, or --rendered")
    every_score = dataclasses.replace(params, score_threshold=EVAL_MIN_SCORE)
    report = evaluate(Path(args.images), Path(args.labels), make_detector(every_score), make_box_fit(params),
                      fit_name=args.fit, score_threshold=args.score_threshold, hue_shift_deg=args.hue_shift)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
        return 0
    r = report
    shifted = f", hues turned by {args.hue_shift:g} deg" if args.hue_shift else ""
    print(f"{r.images} images from {len(r.photos)} photos{shifted}, {r.labelled_fruit} labelled fruit, "
          f"{r.detections} detections ({args.detector}, input {args.input_size or 'as trained'})")
    print(f"mAP@0.5 {r.map50:.3f}, mAP@0.5:0.95 {r.map50_95:.3f} (all scores); at score >= {r.score_threshold:g}: "
          f"precision {r.precision:.3f}, recall {r.recall:.3f}")
    print(f"fit '{r.fit}' on {r.matched} matched apples: {r.fit_failures} failures ({r.fit_failure_rate * 100:.1f} %); "
          f"counting failures as infinite errors: centre error median {r.centre_error_median_px:.2f} px "
          f"(p90 {r.centre_error_p90_px:.2f}), radius error median {r.radius_error_median_pct:.1f} % "
          f"(p90 {r.radius_error_p90_pct:.1f}) of (w + h) / 4")
    print(f"the detection box itself: centre error median {r.box_centre_error_median_px:.2f} px, radius error median "
          f"{r.box_radius_error_median_pct:.1f} %")
    print(f"per image: detector {r.detect_ms:.1f} ms, fit {r.fit_ms:.1f} ms, total {r.total_ms:.1f} ms")
    if args.per_photo:
        print(f"{'photo':<10} {'tiles':>5} {'labelled':>8} {'matched':>7} {'fit failed':>10} {'centre err median (px)':>22}")
        for p in r.photos:
            print(f"{p.photo:<10} {p.tiles:5d} {p.labelled_fruit:8d} {p.matched:7d} {p.fit_failures:10d} "
                  f"{p.centre_error_median_px:22.2f}")
    return 0


def cmd_ros2(args: argparse.Namespace) -> int:
    """The ROS 2 node (needs rclpy: see docs/ros2.md)."""
    try:
        from fruitservo.backends.ros2 import main as ros_main
    except ImportError as exc:
        print(f"fruitservo: the ROS 2 node needs rclpy and the message packages ({exc}); see docs/ros2.md",
              file=sys.stderr)
        return 2
    return ros_main(["fruitservo", *args.ros_args])


def _board(args: argparse.Namespace) -> Board:
    """The calibration target the options name: ``--charuco`` squares with ``--marker``, else ``--board``."""
    from fruitservo.calibration import Board

    key, text = ("--charuco", args.charuco) if args.charuco else ("--board", args.board)
    try:
        cols, rows = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise ConfigError(key, text, "COLSxROWS, e.g. 9x6 (chessboard inner corners) or 7x5 (ChArUco squares)") from exc
    try:
        if args.charuco:
            return Board("charuco", cols, rows, args.square, args.marker, args.dictionary)
        return Board("chessboard", cols, rows, args.square)
    except ValueError as exc:
        raise ConfigError(key, text, str(exc)) from exc


def _images(folder: str) -> tuple[list[Path], list[np.ndarray]]:
    """The folder's images (RGB); one that cannot be read is refused by name."""
    import cv2

    paths = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"))
    if not paths:
        raise FileNotFoundError(f"no images in {folder}")
    images = []
    for path in paths:
        bgr = cv2.imread(str(path))
        if bgr is None:
            raise ValueError(f"{path} is not an image OpenCV can read")
        images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    return paths, images


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Camera intrinsics or the hand-eye transform from chessboard or ChArUco images."""
    from fruitservo.backends.camera import load_intrinsics, save_intrinsics
    from fruitservo.calibration import calibrate_camera, calibrate_hand_eye
    from fruitservo.geometry import matrix_to_rpy

    board = _board(args)
    if args.what == "hand-eye" and not (args.intrinsics and args.poses):
        raise ConfigError("calibrate hand-eye", None, "--intrinsics FILE and --poses FILE.json")
    paths, images = _images(args.images)
    if args.what == "camera":
        args.out = args.out or "camera.yaml"
        camera = calibrate_camera(images, board)
        K = camera.intrinsics.K
        save_intrinsics(args.out, camera.intrinsics, camera.rms_px)
        print(f"{camera.views} of {len(images)} views used ({camera.rejected} rejected for a misdetected corner); "
              f"RMS reprojection error {camera.rms_px:.3f} px")
        print(f"fx {K[0, 0]:.3f} px, fy {K[1, 1]:.3f} px, principal point ({K[0, 2]:.2f}, {K[1, 2]:.2f}) px; "
              f"distortion {np.round(camera.intrinsics.dist, 5).tolist()}")
        print(f"written to {args.out}")
        return 0
    from fruitservo.robot.arm import load_arm

    poses = json.loads(Path(args.poses).read_text())
    arm = load_arm(args.arm)
    by_name = {Path(entry["image"]).name: entry for entry in poses}
    T_base_ee, used = [], []
    for path, image in zip(paths, images):
        entry = by_name.get(path.name)
        if entry is None:
            continue
        T = np.array(entry["T_base_ee"]) if "T_base_ee" in entry else arm.T_base_ee(np.array(entry["q_rad"]))
        T_base_ee.append(T)
        used.append(image)
    result = calibrate_hand_eye(T_base_ee, used, load_intrinsics(args.intrinsics), board)
    xyz, rpy = result.T_ee_cam[:3, 3], matrix_to_rpy(result.T_ee_cam[:3, :3])
    print(f"{result.views} views; board pose spread in the base frame: {result.translation_residual_mm:.2f} mm RMS, "
          f"{result.rotation_residual_deg:.3f} deg RMS")
    print(f"T_ee_cam: xyz {np.round(xyz, 5).tolist()} m, rpy {np.round(rpy, 5).tolist()} rad")
    if args.out:
        import tomli_w

        Path(args.out).write_text(tomli_w.dumps({"hand_eye": {"xyz_m": [float(x) for x in xyz],
                                                              "rpy_rad": [float(x) for x in rpy]}}))
        print(f"written to {args.out} (a [hand_eye] table for --config)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Print the speed figures."""
    from fruitservo.bench import main as bench_main

    bench_main(args.repeats, campaign=not args.no_campaign, json_path=None if args.json is None else Path(args.json),
               history=Path(args.history), record=args.record)
    return 0


def cmd_train_detector(args: argparse.Namespace) -> int:
    """Train the apple detector (needs the ``train`` extra)."""
    from fruitservo.perception.train import TrainSettings, train_detector

    settings = TrainSettings(imgsz=args.imgsz, epochs=args.epochs, time_h=args.time_h, device=args.device)
    if not (args.export_only or args.resume) and not args.dataset:
        raise ConfigError("train-detector", None, "a DATASET folder (or --export-only to export a finished run)")
    if args.export_only:
        from fruitservo.perception.train import export_detector

        onnx = export_detector(Path(args.out), settings)
    else:
        onnx = train_detector(Path(args.dataset or "."), Path(args.out), settings, resume=args.resume)
    print(f"model written to {onnx}")
    return 0


def cmd_quantize_detector(args: argparse.Namespace) -> int:
    """An int8 copy of a YOLO detector, calibrated on a folder of training images."""
    from fruitservo.perception.evaluate import IMAGE_SUFFIXES
    from fruitservo.perception.factory import model_path
    from fruitservo.perception.quantize import quantize_detector

    model = model_path(args.model)
    if not model.is_file():
        raise ConfigError("--model", args.model, "builtin, or the path of an existing ONNX file")
    images = sorted(p for p in Path(args.images).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[: args.max_images] \
        if Path(args.images).is_dir() else []
    if not images:
        raise ConfigError("images", args.images, "a folder of calibration images (training tiles, not held-out ones)")
    out = quantize_detector(model, images, Path(args.out), args.input_size)
    print(f"int8 model written to {out}, calibrated on {len(images)} images at {args.input_size} px; "
          f"check it with fruitservo eval-perception --model {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    parser = argparse.ArgumentParser(prog="fruitservo", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    config = sub.add_parser("config", help="show the resolved parameters")
    config_sub = config.add_subparsers(dest="config_command", required=True)
    show = config_sub.add_parser("show", help="print every parameter")
    show.add_argument("--config", help="TOML file overriding the paper defaults")
    show.add_argument("--toml", action="store_true", help="print as TOML (a file you can edit and pass back)")
    show.set_defaults(func=cmd_config_show)

    demo = sub.add_parser("demo", help="the paper-nonsingular pick on the point engine")
    demo.add_argument("--method", choices=METHODS)
    demo.add_argument("--config", help="TOML file overriding the paper defaults")
    demo.add_argument("--arm", default=DEFAULT_ARM, help="jaka_zu3 (default) or a URDF path")
    demo.add_argument("--json", action="store_true", help="print the summary as JSON")
    demo.add_argument("--plot", metavar="FILE.png", help="draw image errors, depths, v_z and joint speeds")
    demo.set_defaults(func=cmd_demo)

    sim = sub.add_parser("sim", help="a simulated pick in MuJoCo on rendered camera images")
    sim.add_argument("--scenario", default="paper-nonsingular",
                     choices=SCENARIOS)
    sim.add_argument("--method", choices=METHODS)
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--config", help="TOML file overriding the paper defaults")
    sim.add_argument("--arm", default=DEFAULT_ARM, help="jaka_zu3 (default) or a URDF path")
    sim.add_argument("--out", help="run folder (default runs/SCENARIO-METHOD-seedN)")
    sim.add_argument("--video", action="store_true", help="also write camera.mp4 with the detections drawn")
    sim.add_argument("--detector", choices=("color", "yolo"), help="overrides perception.detector")
    sim.add_argument("--json", action="store_true", help="print the summary as JSON")
    sim.set_defaults(func=cmd_sim)

    harvest = sub.add_parser("harvest", help="harvest seeded trees in MuJoCo: scan, pick every apple, drop it in the bin")
    harvest.add_argument("--scenario", default="tree", choices=(TREE,))
    harvest.add_argument("--seed", type=int, default=0, help="the (first) tree's seed")
    harvest.add_argument("--trees", type=int, default=1, help="this many trees, seeds SEED, SEED+1, ...")
    harvest.add_argument("--workers", type=int, default=1, help="worker processes (one tree each at a time)")
    harvest.add_argument("--method", choices=METHODS, help="the servo's method (default: the config file's "
                         "control.method, else fast)")
    harvest.add_argument("--config", help="TOML file overriding the defaults")
    harvest.add_argument("--arm", default=DEFAULT_ARM, help="jaka_zu3 (default) or a URDF path")
    harvest.add_argument("--out", help="run folder (default runs/harvest-tree-seedN; one per tree below it for --trees)")
    harvest.add_argument("--video", action="store_true", help="also write harvest.mp4 (overview and hand camera)")
    harvest.set_defaults(func=cmd_harvest)

    campaign = sub.add_parser("campaign", help="many seeded trials, local processes or a Dask cluster")
    campaign.add_argument("--scenario", default="paper-nonsingular", choices=(*SCENARIOS, TREE),
                          help="a pick scenario, or tree: each trial harvests a whole seeded tree (--engine mujoco)")
    campaign.add_argument("--method", choices=METHODS, help="the servo's method (default: the config file's "
                          "control.method, else continuous; fast for tree)")
    campaign.add_argument("--trials", type=int, default=100)
    campaign.add_argument("--seed", type=int, default=0)
    campaign.add_argument("--engine", choices=("point", "mujoco"), default="point")
    where = campaign.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: all cores)")
    where.add_argument("--scheduler", help="address of a Dask scheduler, e.g. tcp://10.0.0.5:8786")
    campaign.add_argument("--config", help="TOML file overriding the paper defaults")
    campaign.add_argument("--detector", choices=("color", "yolo"), help="overrides perception.detector (mujoco engine)")
    campaign.add_argument("--out", help="campaign folder (resumed if it exists)")
    campaign.add_argument("--arm", default=DEFAULT_ARM, help="jaka_zu3 (default), ur5e or a URDF path")
    campaign.set_defaults(func=cmd_campaign)

    faults = sub.add_parser("faults", help="the fault table: seeded picks with one injected fault each")
    faults.add_argument("--engine", choices=("point", "mujoco", "ros2"), default="point",
                        help="ros2: through the node's own callbacks (needs rclpy: .venv-ros)")
    faults.add_argument("--trials", type=int, default=300, help="trials per fault")
    faults.add_argument("--fault", action="append", help="only this fault (repeatable; default: all)")
    faults.add_argument("--seed", type=int, default=0)
    faults.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    faults.add_argument("--out", help="folder for rows.json and summary.json")
    faults.set_defaults(func=cmd_faults)

    audit = sub.add_parser("reach-audit", help="search independently for goal poses of picks declared unreachable")
    audit.add_argument("folder", help="a campaign folder (its campaign.json and trials.csv)")
    audit.add_argument("--sample", type=int, default=50, help="how many unreachable picks to search again")
    audit.add_argument("--arm", default=DEFAULT_ARM)
    audit.add_argument("--outcomes", action="store_true",
                       help="grade every pick instead: search again for the true fruit's goal of each pick not "
                            "reached, whatever its status, and print the share of the reachable ones reached under 3 mm")
    audit.set_defaults(func=cmd_reach_audit)

    compare = sub.add_parser("compare", help="compare methods on the same seeded trials")
    compare.add_argument("--scenario", default="paper-nonsingular",
                         choices=SCENARIOS)
    compare.add_argument("--methods", default=",".join(METHODS))
    compare.add_argument("--trials", type=int, default=100)
    compare.add_argument("--seed", type=int, default=0)
    compare.add_argument("--engine", choices=("point", "mujoco"), default="point")
    where = compare.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    where.add_argument("--scheduler")
    compare.add_argument("--config", help="TOML file overriding the paper defaults")
    compare.add_argument("--out")
    compare.add_argument("--arm", default=DEFAULT_ARM, help="jaka_zu3 (default), ur5e or a URDF path")
    compare.set_defaults(func=cmd_compare)

    experiment = sub.add_parser("experiment", help="the paper's experiments with a report")
    experiment.add_argument("which", choices=("paper",))
    experiment.add_argument("--trials", type=int, default=20)
    experiment.add_argument("--seed", type=int, default=0)
    experiment.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    experiment.add_argument("--out", default="runs/experiment-paper")
    experiment.add_argument("--arm", default=DEFAULT_ARM, help="jaka_zu3 (the paper's, default), ur5e or a URDF path")
    experiment.set_defaults(func=cmd_experiment)

    evalp = sub.add_parser("eval-perception", help="detection and fit figures on a YOLO-format labelled folder")
    evalp.add_argument("images", nargs="?")
    evalp.add_argument("labels", nargs="?")
    evalp.add_argument("--rendered", action="store_true", help="rendered views with known truth instead of a folder")
    evalp.add_argument("--detector", choices=("yolo", "color"), default="yolo")
    evalp.add_argument("--model", help="YOLO ONNX file (default: the shipped apple model)")
    evalp.add_argument("--score-threshold", type=float, default=0.25,
                       help="the operating point (precision, recall, the fit's apples); mAP is over all scores")
    evalp.add_argument("--fit", choices=FIT_METHODS, default=PerceptionParams().fit,
                       help="the fruit's circle in a box: hsv (the paper's), edge or box")
    evalp.add_argument("--hue-shift", type=float, default=0.0, help="turn every hue by this many degrees first "
                       "(60: red apples become yellow-green)")
    evalp.add_argument("--per-photo", action="store_true", help="print a row per source photo")
    evalp.add_argument("--class-id", type=int, default=-1, help="YOLO class to keep (-1: any)")
    evalp.add_argument("--input-size", type=int, default=0, help="YOLO input long side for dynamic models (0: as trained)")
    evalp.add_argument("--json", action="store_true")
    evalp.set_defaults(func=cmd_eval_perception)

    ros2 = sub.add_parser("ros2", help="run the servo as a ROS 2 node (parameters via --ros-args -p NAME:=VALUE)")
    ros2.set_defaults(func=cmd_ros2)  # everything after "ros2" goes to rclpy

    calib = sub.add_parser("calibrate", help="camera intrinsics or hand-eye transform from chessboard or ChArUco images")
    calib.add_argument("what", choices=("camera", "hand-eye"))
    calib.add_argument("images", help="folder of board images")
    calib.add_argument("--board", default="9x6", help="chessboard inner corners, COLSxROWS (seen whole in each view)")
    calib.add_argument("--charuco", help="a ChArUco board instead: squares COLSxROWS (views may show part of it)")
    calib.add_argument("--marker", type=float, default=0.0, help="ChArUco marker size, m")
    calib.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco markers' OpenCV dictionary")
    calib.add_argument("--square", type=float, default=0.025, help="square size, m")
    calib.add_argument("--intrinsics", help="hand-eye: the camera's calibration file")
    calib.add_argument("--poses", help="hand-eye: JSON list of {image, q_rad | T_base_ee}")
    calib.add_argument("--arm", default=DEFAULT_ARM)
    calib.add_argument("--out", help="camera: intrinsics file (.yaml); hand-eye: a TOML with [hand_eye]")
    calib.set_defaults(func=cmd_calibrate)

    bench = sub.add_parser("bench", help="print speed figures")
    bench.add_argument("--repeats", type=int, default=20, help="closed-loop runs per figure")
    bench.add_argument("--no-campaign", action="store_true", help="skip the campaign throughput figures")
    bench.add_argument("--json", metavar="FILE", help="also write the figures, machine and commit as JSON")
    bench.add_argument("--history", default="benchmarks/history.jsonl",
                       help="record of earlier figures (JSON lines): each figure is printed beside the last one "
                            "measured on the same machine")
    bench.add_argument("--record", action="store_true", help="append these figures to --history")
    bench.set_defaults(func=cmd_bench)

    train = sub.add_parser("train-detector", help="train the YOLO apple detector (extra: train)")
    train.add_argument("dataset", nargs="?", help="YOLO-format folder with images/ and labels/ (not with --export-only)")
    train.add_argument("--out", default="runs/detector")
    train.add_argument("--imgsz", type=int, default=416)
    train.add_argument("--epochs", type=int, default=300)
    train.add_argument("--time-h", type=float, default=None, help="wall-time budget in hours")
    train.add_argument("--resume", action="store_true", help="go on with the interrupted run in --out")
    train.add_argument("--device", default="cpu")
    train.add_argument("--export-only", action="store_true", help="validate and export the best checkpoint in --out")
    train.set_defaults(func=cmd_train_detector)

    quant = sub.add_parser("quantize-detector", help="int8 copy of a YOLO detector, calibrated on training images")
    quant.add_argument("images", help="folder of calibration images (training tiles)")
    quant.add_argument("--model", default="builtin", help="builtin (the shipped float model) or an ONNX file")
    quant.add_argument("--out", default="model_int8.onnx")
    quant.add_argument("--input-size", type=int, default=PerceptionParams().yolo_input_px)
    quant.add_argument("--max-images", type=int, default=100)
    quant.set_defaults(func=cmd_quantize_detector)
    return parser


# The optional dependency each extra of the package brings (pyproject.toml), by the module that imports it.
EXTRA_OF_MODULE = {"mujoco": "sim", "cv2": "sim", "onnxruntime": "perception", "distributed": "campaign",
                   "dask": "campaign", "pymodbus": "hardware", "serial": "hardware", "ultralytics": "train",
                   "onnx": "train", "rclpy": "the ROS 2 environment (.venv-ros, scripts/setup)"}


def missing_extra(exc: ImportError) -> str:
    """What to install for a missing optional dependency, from the import error."""
    module = (exc.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(module)
    if extra is None:
        return f"a module it needs is missing ({exc})"
    if module == "rclpy":
        return f"needs rclpy: run it in {extra}"
    return f"needs the optional dependency {module!r}: pip install 'fruitservo[{extra}]'"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fruitservo`` command."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and args.command != "ros2":
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.ros_args = extra
    try:
        return int(args.func(args))
    except ImportError as exc:
        print(f"fruitservo {args.command}: {missing_extra(exc)}", file=sys.stderr)
        return 2
    except (ConfigError, OSError, ValueError) as exc:
        print(f"fruitservo: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
