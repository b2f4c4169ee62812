"""The ``octofuse`` command line: thin wrappers over the API, one module per command.

The promise: every user error (missing or corrupt files, bad option values, files that
cannot be written, a missing optional dependency) prints one line ``octofuse: error: ...``
and exits with code 2, argparse's own errors included; outputs are written atomically at
the end. Anything else is a bug: one line ``octofuse: internal error: ...``, exit code 1
(``OCTOFUSE_TRACEBACK=1`` shows the traceback).
"""

from __future__ import annotations

import os
import sys
from typing import Optional, Sequence

from octofuse import __version__
from octofuse._support.extras import MissingExtraError
from octofuse.captures import CaptureError
from octofuse.cli import (convert, datasets, demo, evaluate, export, info, project, simulate,
                          sweep, view)
from octofuse.cli import compare, crop, frontiers, merge  # issue 16
from octofuse.cli.common import (MAX_LINE, Parser, UsageError, fail, one_line, os_error_words,
                                 short_line)
from octofuse._support.files import OutputError
from octofuse.map import MapFileError

COMMANDS = (convert, datasets, info, export, view, simulate, project, evaluate, demo,
            merge, compare, crop, frontiers, sweep)


def build_parser() -> Parser:
    parser = Parser(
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
    except (UsageError, CaptureError, MapFileError, MissingExtraError, ValueError,
            OutputError) as e:
        return fail(str(e))
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except OSError as e:
        return fail(os_error_words(e))
    except KeyboardInterrupt:
        print("octofuse: interrupted; nothing written", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: one line, unless asked for the traceback
        if os.environ.get("OCTOFUSE_TRACEBACK"):
            raise
        print(short_line(f"octofuse: internal error: {type(e).__name__}: {one_line(e)}",
                         MAX_LINE - 53) + " (please report it; OCTOFUSE_TRACEBACK=1 shows where)",
              file=sys.stderr)
        return 1
