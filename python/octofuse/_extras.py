"""Optional dependencies: the extras of ``pip install 'octofuse[...]'`` and the one-line
error a missing one gives."""

from __future__ import annotations

import importlib
from types import ModuleType

#: module -> (pip extra, distribution the extra installs)
EXTRAS = {
    "open3d": ("sim", "open3d-cpu"),
    "matplotlib": ("plots", "matplotlib"),
    "rosbags": ("ros", "rosbags"),
    "distributed": ("distributed", "dask[distributed]"),
    "rerun": ("viz", "rerun-sdk"),
}


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra to install."""


def require(module: str, what: str) -> ModuleType:
    """Imports ``module`` (e.g. ``"open3d"``, ``"matplotlib.pyplot"``) or raises
    :class:`MissingExtraError`: ``"{what} needs open3d-cpu: pip install 'octofuse[sim]'"``."""
    top = module.split(".")[0]
    extra, dist = EXTRAS[top]
    try:
        return importlib.import_module(module)
    except ImportError as e:
        if e.name is not None and e.name.split(".")[0] != top:
            raise  # the extra is there but one of its own dependencies is broken
        if "shared object" in str(e):
            raise MissingExtraError(f"{what} needs {dist}, which is installed but cannot load "
                                    f"a library ({e}); scripts/setup.sh installs the Debian "
                                    "libraries it needs") from None
        raise MissingExtraError(f"{what} needs {dist}: pip install 'octofuse[{extra}]'") from None
