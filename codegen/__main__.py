"""Command line: ``python -m codegen build [MODEL ...] [--out DIR] [--force]``,
``python -m codegen check [MANIFEST ...]``."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from codegen.build import REPO_ROOT, BuildError, build_fmus, find_manifests
from codegen.manifest import ManifestError, load_manifest


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m codegen", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="generate, compile and zip the model FMUs")
    build.add_argument("models", nargs="*", metavar="MODEL",
                       help="model names, model directories or manifest files "
                            "(default: every fmus/models/*/manifest.toml)")
    build.add_argument("--out", type=Path, default=REPO_ROOT / "build",
                       help="output directory (default: %(default)s)")
    build.add_argument("--force", action="store_true", help="rebuild even when up to date")
    build.add_argument("-j", "--jobs", type=int, default=2, help="parallel compilations")
    build.add_argument("-v", "--verbose", action="store_true", help="show compiler commands")
    check = sub.add_parser("check", help="validate manifests against the rules of MANIFEST.md")
    check.add_argument("models", nargs="*", metavar="MODEL",
                       help="model names, model directories or manifest files (default: all)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    level = logging.DEBUG if getattr(args, "verbose", False) else logging.INFO
    logging.basicConfig(level=level, format="%(message)s")
    try:
        if args.command == "build":
            paths = build_fmus(args.models or None, out=args.out, jobs=args.jobs,
                               force=args.force)
            for path in paths:
                print(path)
            return 0
        failed = 0
        manifests = find_manifests(args.models or None)
        for path in manifests:
            try:
                m = load_manifest(path)
            except ManifestError as exc:
                failed += 1
                print(exc, file=sys.stderr)
            else:
                print(f"{path}: ok ({m.name}, {len(m.variables)} variables, "
                      f"{len(m.states)} states)")
        if not manifests:
            print("no manifests found", file=sys.stderr)
        return 1 if failed else 0
    except (ManifestError, BuildError) as exc:
        print(exc, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
