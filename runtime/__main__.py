"""Command line: ``python -m runtime COMMAND``. Errors are one line and a non-zero exit."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SHARED_DATA = ROOT.parent / "shared" / "data"
DEFAULT_DATASET = ROOT / "build" / "dataset"


def _build_dataset(args) -> int:
    from .dataset_build import BuildConfig, build_dataset, format_stats
    config = BuildConfig(shared_data=Path(args.data), out_dir=Path(args.out), seed=args.seed,
                         limit_per_source=args.limit, workers=args.workers)
    stats = build_dataset(config, progress=not args.quiet)
    print(f"dataset in {config.out_dir}")
    print(format_stats(stats))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m runtime", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build-dataset", help="build the training set from mocap")
    build.add_argument("--data", default=str(DEFAULT_SHARED_DATA),
                       help="folder with the mocap archives (default: ../shared/data)")
    build.add_argument("--out", default=str(DEFAULT_DATASET), help="output folder")
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--limit", type=int, default=None,
                       help="use only this many takes per source (a quick look)")
    build.add_argument("--workers", type=int, default=2)
    build.add_argument("--quiet", action="store_true", help="no progress bars")
    build.set_defaults(run=_build_dataset)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
