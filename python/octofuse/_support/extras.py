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
    "scipy": ("sensor-models", "scipy"),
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


def missing(needs) -> list:
    """Of ``needs`` [(module, what it is for)], the ones that cannot be imported, as
    (module, what, distribution, extra); the import errors of an installed extra's own
    broken dependencies propagate as :func:`require`'s do."""
    out = []
    for module, what in needs:
        try:
            require(module, what)
        except MissingExtraError:
            extra, dist = EXTRAS[module.split(".")[0]]
            out.append((module, what, dist, extra))
    return out


def require_all(needs, who: str) -> None:
    """Raises one :class:`MissingExtraError` naming every missing extra of ``needs``
    [(module, what it is for)] at once: ``"{who} needs open3d-cpu (the simulator) and
    matplotlib (the figures; or pass --no-plots): pip install 'octofuse[sim,plots]'"``."""
    gone = missing(needs)
    if not gone:
        return
    parts = [f"{dist} ({what})" for _, what, dist, _ in gone]
    listed = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    extras = ",".join(dict.fromkeys(extra for *_, extra in gone))
    raise MissingExtraError(f"{who} needs {listed}: pip install 'octofuse[{extras}]'")
