"""The package's layers: imports run one way, from the commands down to the core."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "octofuse"

# Lowest first; a module may import from its own layer and the ones below it.
LAYERS = [
    ("octofuse._core", "octofuse._support", "octofuse.poses"),
    ("octofuse.sensors", "octofuse.map"),
    ("octofuse.captures", "octofuse.grid2d", "octofuse.io", "octofuse.config"),
    ("octofuse.datasets", "octofuse.pipeline"),
    ("octofuse.eval", "octofuse.distributed", "octofuse.viewer"),
    ("octofuse.cli", "octofuse"),
]


def layer(module: str) -> int:
    best, level = "", None
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > len(best):
                best, level = p, i
    assert level is not None, f"{module} is in no layer"
    return level


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.startswith("octofuse"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("octofuse"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                # "from octofuse.eval import plots" imports the module octofuse.eval.plots
                is_module = (PACKAGE.parent / sub.replace(".", "/")).with_suffix(".py").exists() \
                    or (PACKAGE.parent / sub.replace(".", "/")).is_dir() or a.name == "_core"
                yield sub if is_module else node.module


def test_no_import_runs_upward():
    upward = []
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) > 30
    for path in modules:
        name = module_name(path)
        for imported in imports(path):
            if layer(imported) > layer(name):
                upward.append(f"{name} imports {imported}")
    assert upward == []


def test_the_map_knows_nothing_of_evaluation_or_files_of_datasets():
    for module in ("map.py", "sensors/__init__.py", "poses.py", "grid2d.py", "captures.py"):
        found = list(imports(PACKAGE / module))
        assert not [m for m in found if m.startswith(("octofuse.eval", "octofuse.datasets",
                                                      "octofuse.cli"))], module


def test_at_most_ten_top_level_modules():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 10, top
