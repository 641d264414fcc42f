"""Reading YAML spec files with line numbers, so that every error can name where it is."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from gfc.errors import SpecError

PathKey = tuple[str | int, ...]


class LocatedYAML:
    """A parsed YAML document plus the line of every mapping entry and sequence item."""

    def __init__(self, data: Any, lines: dict[PathKey, int], file: str | None) -> None:
        self.data, self.lines, self.file = data, lines, file

    def line(self, path: PathKey) -> int | None:
        """The 1-based line of ``path`` or of its nearest ancestor that has one."""
        p = tuple(path)
        while p:
            if p in self.lines:
                return self.lines[p]
            p = p[:-1]
        return None

    def error(self, problem: str, path: PathKey, entry: str | None = None) -> SpecError:
        return SpecError(problem, file=self.file, entry=entry, line=self.line(path))


def _walk(node: yaml.Node, path: PathKey, lines: dict[PathKey, int]) -> None:
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value if isinstance(k, yaml.ScalarNode) else str(k)
            lines[(*path, key)] = k.start_mark.line + 1
            _walk(v, (*path, key), lines)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            lines[(*path, i)] = v.start_mark.line + 1
            _walk(v, (*path, i), lines)


def load_yaml(path: str | Path) -> LocatedYAML:
    """Parse a YAML file; a missing or unparsable file is a SpecError naming it."""
    p = Path(path)
    if not p.exists():
        raise SpecError("file not found", file=str(p))
    if not p.is_file():
        raise SpecError("not a file", file=str(p))
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the file ({exc})", file=str(p)) from None
    return parse_yaml(text, file=str(p))


def parse_yaml(text: str, *, file: str | None = None) -> LocatedYAML:
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise SpecError(f"not valid YAML: {problem}", file=file, line=line) from None
    lines: dict[PathKey, int] = {}
    if root is not None:
        _walk(root, (), lines)
    return LocatedYAML(data, lines, file)
