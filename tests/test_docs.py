"""The README and docs/ say what the code does: the demo's output, the two commands, CI's
command, the documents they point to, the notebooks' generator."""

import importlib.util
import re
import subprocess

import pytest

from conftest import OCTOFUSE, ROOT

README = (ROOT / "README.md").read_text()
DOCS = sorted((ROOT / "docs").glob("*.md"))


def test_readme_demo_block_is_the_demo_output(tmp_path):
    block = README.split("What `octofuse demo` prints")[1].split("```\n")[1]
    p = subprocess.run(OCTOFUSE + ["demo", "-o", str(tmp_path / "demo"), "--no-plots"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[-1].startswith("wrote ")
    assert "\n".join(lines[:-1]) + "\n" == block


def test_the_two_commands_and_ci():
    commands = re.findall(r"^(bash scripts/setup\.sh && .*)$", README, re.M)
    assert commands == ["bash scripts/setup.sh && .venv/bin/octofuse demo",
                        "bash scripts/setup.sh && .venv/bin/python3 -m pytest"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert commands[1] in ci.splitlines()  # the test command itself, on a line of its own
    assert "export PATH=/usr/sbin:/usr/bin:/sbin:/bin" in ci  # the stock system's PATH


def test_tests_find_octofuse_without_path():
    # `.venv/bin/python3 -m pytest` does not put .venv/bin on PATH: run conftest.OCTOFUSE
    for path in (ROOT / "tests").rglob("*.py"):
        if path.name != "test_docs.py":
            assert 'which("octofuse")' not in path.read_text(), path.name


def test_docs_are_ours_and_commands_say_python3():
    texts = {"README.md": README, **{f"docs/{p.name}": p.read_text() for p in DOCS}}
    for name, text in texts.items():
        assert "DESIGN.md" not in text, name
        # a command starting with `python ` (not python3) in code or backticks
        assert not re.search(r"(^|`|\$ )python (?!.*bindings)", text, re.M), name
    for target in re.findall(r"\]\((docs/[^)#]+)", README):
        assert (ROOT / target).is_file(), target
    for path in (ROOT / "python" / "octofuse").rglob("*.py"):
        for target in re.findall(r"docs/[a-z_]+\.md", path.read_text()):
            assert (ROOT / target).is_file(), f"{path.name} points to {target}"
    assert {p.name for p in DOCS} >= {"design.md", "conventions.md", "formats.md", "metrics.md"}


def test_make_notebooks_writes_the_stored_bytes_every_run(tmp_path, capsys):
    pytest.importorskip("nbformat")
    spec = importlib.util.spec_from_file_location("make_notebooks",
                                                  ROOT / "scripts" / "make_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    first = {p.name: p.read_bytes() for p in module.main(tmp_path / "a")}
    second = {p.name: p.read_bytes() for p in module.main(tmp_path / "b")}
    assert first == second
    stored = {name: (ROOT / "notebooks" / name).read_bytes() for name in first}
    assert stored == first, "notebooks/ differ from scripts/make_notebooks.py's: regenerate"


def _options():
    """Per command, its options as the help shows them, and their former names (hidden)."""
    import argparse

    from octofuse.cli import build_parser

    [sub] = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    shown, former = {}, {}
    for command, parser in sub.choices.items():
        for action in parser._actions:
            into = former if action.help == argparse.SUPPRESS else shown
            into.setdefault(command, set()).update(action.option_strings)
    return shown, former


def test_the_readme_cli_summary_shows_each_commands_options_by_their_names():
    shown, former = _options()
    block = README.split("## CLI\n\n```sh\n")[1].split("```")[0]
    commands = re.split(r"^octofuse ", block, flags=re.M)[1:]
    assert len(commands) >= 10
    for text in commands:
        command = text.split()[0]
        for option in re.findall(r"(?<![\w-])--?[a-z][a-z0-9-]*", text):
            assert option in shown[command], f"octofuse {command} has no {option}"
    # and no document shows an option by a former name
    names = {name for names in former.values() for name in names}
    for path in [ROOT / "README.md", *DOCS]:
        used = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", path.read_text()))
        assert not used & names, (path.name, used & names)
