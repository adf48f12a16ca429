"""Train DDPG (nature, other or vcep replay capacity) on the path-planning env.

    python scripts/train.py                          # the tuned preset on the default scene
    python scripts/train.py --preset paper           # the paper's settings
    python scripts/train.py --config my.toml --seed 3  # a file of Config fields, then flags
    python scripts/train.py --variant nature --episodes 500 --seed 3
    python scripts/train.py --resume runs/<name>     # continue exactly from the last checkpoint

Settings: `Config()`, then the preset (`vcep_mj/presets/*.toml`), then `--config FILE`, then the
flags (every one comes from `vcep_mj.config.Config`); config.json records the result. Ctrl-C (or
SIGTERM) writes a checkpoint, closes the recording in progress and prints how to resume. Exit code
2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from vcep_mj.cli import ArgumentParser, UsageError, add_config_flags, config_from_args, fail, given_flags
from vcep_mj.config import build_config, preset_names
from vcep_mj.errors import VcepError
from vcep_mj.run import Interrupted, Run, RunFolder


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs"), help="parent folder of run folders (default: runs)")
    parser.add_argument("--name", type=str, default=None, help="run folder name (default: <variant>_seed<seed>_<time>)")
    parser.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR", help="continue this run")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--preset",
        default="tuned",
        help=f"stored settings to start from: {', '.join(preset_names())} (default: tuned, the project's best; "
        "paper: the paper's settings)",
    )
    parser.add_argument(
        "--config", type=Path, default=None, metavar="FILE", help="a TOML or JSON file of Config fields"
    )
    add_config_flags(parser)
    args = parser.parse_args(argv)
    try:
        if args.resume is not None:
            if given_flags(args) or args.config or args.preset != "tuned":
                raise UsageError("--resume continues with the run's saved config; drop the other settings")
            run = Run.resume(args.resume)
            if run.complete:
                print(f"run {args.resume} is complete ({run.cfg.episodes} episodes, evaluated); nothing to do")
                return 0
            print(f"resuming {args.resume} at episode {run.start_episode}")
        else:
            base = build_config(args.preset, args.config)
            base.extra = {**base.extra, "preset": args.preset, "config_file": str(args.config) if args.config else None}
            cfg = config_from_args(args, base)
            name = args.name or f"{cfg.variant}_seed{cfg.seed}_{time.strftime('%Y%m%d-%H%M%S')}"
            folder = RunFolder.child(args.out, name)
            run = Run.create(folder, cfg, overwrite=args.overwrite)
            print(f"run folder: {folder.path}")
        summary = run.train(progress=not args.no_progress)
    except (UsageError, VcepError) as err:
        fail(str(err))
    except Interrupted:
        print(f"Resume with: python scripts/train.py --resume {run.dir}")
        return 130 if run.stop_signal == "SIGINT" else 143
    baseline = run.folder.read_json("baseline.json") or {}
    for layout, s in summary["final_eval"].items():
        print(
            f"final evaluation on {layout}: success {s['success_rate']:.2f}, collisions {s['collisions']:.1f}, "
            f"SPL {s['spl']:.2f}, return {s['return']:.1f}"
        )
        if layout in baseline:
            b = baseline[layout]
            print(f"  scripted baseline there: success {b['success_rate']:.2f}, collisions {b['collisions']:.1f}")
    print(f"{summary['env_steps_per_s']:.0f} env steps/s; results in {run.dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
