"""YAML as octofuse reads it (configs, a map's ``.bt.yaml``, intrinsics files, map_server
maps): PyYAML's safe loader without anchors and aliases, nested at most
:data:`MAX_DEPTH` deep, from files of at most :data:`MAX_YAML_BYTES`.

Aliases are what let a few hundred bytes expand into gigabytes ("billion laughs": each
level refers to the one before ten times); none of octofuse's files needs them, so they
are refused where they appear, before anything is expanded. What is read is then at most
as large as the text.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import yaml

#: the largest YAML file read (a config lists its inputs: a few hundred bytes each)
MAX_YAML_BYTES = 16 * 2 ** 20
#: the deepest nesting of mappings and lists taken (configs need 3)
MAX_DEPTH = 64


class YamlError(ValueError):
    """A YAML file or text that is refused; the message names it and the line."""


class _Refused(yaml.YAMLError):
    def __init__(self, problem: str, mark) -> None:
        super().__init__(problem)
        self.problem, self.problem_mark = problem, mark


class NoAliasLoader(yaml.SafeLoader):
    """The safe loader, refusing anchors (``&name``) and aliases (``*name``) and nesting
    deeper than MAX_DEPTH."""

    _depth = 0

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise _Refused(f"an alias (*{event.anchor}): anchors and aliases are not "
                           "accepted", event.start_mark)
        if getattr(event, "anchor", None) is not None:
            raise _Refused(f"an anchor (&{event.anchor}): anchors and aliases are not "
                           "accepted", event.start_mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Refused(f"nested more than {MAX_DEPTH} deep", event.start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def parse_yaml(text: str, source: str | os.PathLike):
    """The value of a YAML text (``source`` names it in errors); YamlError if it is not
    YAML, holds anchors or aliases, or is nested too deeply."""
    try:
        return yaml.load(text, Loader=NoAliasLoader)
    except _Refused as e:
        where = e.problem_mark
        line = f"line {where.line + 1}: " if where is not None else ""
        raise YamlError(f"{source}: {line}{e.problem}") from None
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        line = f" (line {where.line + 1})" if where is not None else ""
        raise YamlError(f"{source}: not valid YAML{line}") from None
    except RecursionError:
        raise YamlError(f"{source}: nested too deeply") from None


def read_yaml(path: str | os.PathLike, errors: str = "strict"):
    """The value of a YAML file: a regular file of at most MAX_YAML_BYTES, UTF-8 text (with
    ``errors="replace"``, any bytes), parsed by :func:`parse_yaml`. FileNotFoundError if it
    is missing, YamlError (a ValueError naming the file) for everything else."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: no such file") from None
    except OSError as e:
        raise YamlError(f"{p}: cannot read ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise YamlError(f"{p}: is a folder, not a YAML file")
    if not stat.S_ISREG(st.st_mode):
        raise YamlError(f"{p}: is not a regular file")
    if st.st_size > MAX_YAML_BYTES:
        raise YamlError(f"{p}: {st.st_size} bytes, more than a YAML file octofuse reads "
                        f"({MAX_YAML_BYTES} bytes)")
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_YAML_BYTES + 1)
    except OSError as e:
        raise YamlError(f"{p}: cannot read ({e.strerror})") from None
    if len(data) > MAX_YAML_BYTES:
        raise YamlError(f"{p}: more than {MAX_YAML_BYTES} bytes")
    try:
        text = data.decode("utf-8", errors)
    except UnicodeDecodeError:
        raise YamlError(f"{p}: not a text (YAML) file") from None
    return parse_yaml(text, p)
