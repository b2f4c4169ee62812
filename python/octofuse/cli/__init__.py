"""The ``octofuse`` command line: thin wrappers over the API, one module per command.

User errors (missing or corrupt files, bad option values) print one line
``octofuse: error: ...`` and exit with code 2; outputs are written atomically at the end.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence

from octofuse import __version__
from octofuse.captures import CaptureError
from octofuse.cli import convert, datasets, demo, evaluate, export, info, project, simulate
from octofuse.cli import compare, crop, frontiers, merge  # issue 16
from octofuse.cli.common import EXIT_USAGE, UsageError
from octofuse.map import MapFileError

COMMANDS = (convert, datasets, info, export, simulate, project, evaluate, demo,
            merge, compare, crop, frontiers)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="octofuse",
        description="Fuse depth cameras and 2D lasers into one OctoMap occupancy octree.")
    parser.add_argument("--version", action="version", version=f"octofuse {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (UsageError, CaptureError, MapFileError, FileNotFoundError, IsADirectoryError,
            PermissionError, FileExistsError, ValueError) as e:
        print(f"octofuse: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("octofuse: interrupted; nothing written", file=sys.stderr)
        return 130


