"""``fruitservo`` command line: config, demo, bench, train-detector."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fruitservo.config import METHODS, ConfigError, FruitservoConfig, describe, from_dict, load_config, to_dict


def _config_with_method(path: str | None, method: str | None) -> FruitservoConfig:
    cfg = load_config(path)
    return from_dict({"control": {"method": method}}, cfg) if method else cfg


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
    from fruitservo.control.servo import Servo
    from fruitservo.loop import run_trial
    from fruitservo.metrics import summarize
    from fruitservo.robot.arm import load_arm
    from fruitservo.sim.scenarios import paper_nonsingular

    cfg = _config_with_method(args.config, args.method)
    arm = load_arm(args.arm)
    scenario = paper_nonsingular(arm, cfg)
    record = run_trial(scenario.point_sim(arm, cfg), Servo(arm, cfg))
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


def _print_summary(title: str, s: object) -> None:
    print(f"{title}: {s.status} ({s.detail})")
    print(f"motion time {s.motion_time_s:.2f} s = alignment {s.alignment_time_s:.2f} s + approach {s.approach_time_s:.2f} s")
    print(f"final fruit position in the camera frame ({s.final_x_mm:.2f}, {s.final_y_mm:.2f}, {s.final_z_mm:.2f}) mm, "
          f"error {s.error_mm:.2f} mm (x {s.error_x_mm:+.2f}, y {s.error_y_mm:+.2f}, z {s.error_z_mm:+.2f})")
    print(f"orientation drift RPY ({s.drift_roll_rad:.4f}, {s.drift_pitch_rad:.4f}, {s.drift_yaw_rad:.4f}) rad")
    print(f"peak joint speed {s.peak_joint_speed_rad_s:.3f} rad/s, smallest singular value {s.min_sigma:.3f}")


def cmd_sim(args: argparse.Namespace) -> int:
    """One MuJoCo pick on rendered images, written to a run folder."""
    from fruitservo.robot.arm import load_arm
    from fruitservo.runs import run_sim

    cfg = _config_with_method(args.config, args.method)
    out = Path(args.out or f"runs/{args.scenario}-{cfg.control.method}-seed{args.seed}")
    run = run_sim(load_arm(args.arm), cfg, args.scenario, args.seed, out, args.video, progress=not args.json)
    if args.json:
        print(json.dumps({"scenario": args.scenario, "method": cfg.control.method, "seed": args.seed,
                          "out": str(out), **run.summary.as_dict()}, indent=2))
    else:
        _print_summary(f"scenario {args.scenario}, method {cfg.control.method}, seed {args.seed}", run.summary)
        print(f"run folder: {out}")
    return 0 if run.summary.success else 1


def cmd_bench(args: argparse.Namespace) -> int:
    """Print the speed figures."""
    from fruitservo.bench import main as bench_main

    bench_main(args.repeats)
    return 0


def cmd_train_detector(args: argparse.Namespace) -> int:
    """Train the apple detector (needs the ``train`` extra)."""
    from fruitservo.perception.train import TrainSettings, train_detector

    settings = TrainSettings(imgsz=args.imgsz, epochs=args.epochs, time_h=args.time_h, device=args.device)
    onnx = train_detector(Path(args.dataset), Path(args.out), settings)
    print(f"model written to {onnx}")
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
    demo.add_argument("--arm", default="jaka_zu3", help="jaka_zu3 (default) or a URDF path")
    demo.add_argument("--json", action="store_true", help="print the summary as JSON")
    demo.add_argument("--plot", metavar="FILE.png", help="draw image errors, depths, v_z and joint speeds")
    demo.set_defaults(func=cmd_demo)

    sim = sub.add_parser("sim", help="a simulated pick in MuJoCo on rendered camera images")
    sim.add_argument("--scenario", default="paper-nonsingular",
                     choices=("paper-nonsingular", "paper-singular", "disturbed", "orchard"))
    sim.add_argument("--method", choices=METHODS)
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--config", help="TOML file overriding the paper defaults")
    sim.add_argument("--arm", default="jaka_zu3", help="jaka_zu3 (default) or a URDF path")
    sim.add_argument("--out", help="run folder (default runs/SCENARIO-METHOD-seedN)")
    sim.add_argument("--video", action="store_true", help="also write camera.mp4 with the detections drawn")
    sim.add_argument("--json", action="store_true", help="print the summary as JSON")
    sim.set_defaults(func=cmd_sim)

    bench = sub.add_parser("bench", help="print speed figures")
    bench.add_argument("--repeats", type=int, default=20, help="closed-loop runs per figure")
    bench.set_defaults(func=cmd_bench)

    train = sub.add_parser("train-detector", help="train the YOLO apple detector (extra: train)")
    train.add_argument("dataset", help="YOLO-format folder with images/ and labels/")
    train.add_argument("--out", default="runs/detector")
    train.add_argument("--imgsz", type=int, default=416)
    train.add_argument("--epochs", type=int, default=300)
    train.add_argument("--time-h", type=float, default=None, help="wall-time budget in hours")
    train.add_argument("--device", default="cpu")
    train.set_defaults(func=cmd_train_detector)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fruitservo`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, FileNotFoundError) as exc:
        print(f"fruitservo: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
