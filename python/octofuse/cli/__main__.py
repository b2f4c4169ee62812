"""``python3 -m octofuse.cli``: the same as the ``octofuse`` command."""

import sys

from octofuse.cli import main

sys.exit(main())
