"""The paper's tasks as data: task specs (YAML) and their compilation to factor graphs."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from gfc.errors import GFCError


def task_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".yaml"))


def task_path(name: str) -> Path:
    """The spec file of a shipped task, or a path to a spec file."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    f = resources.files(__name__) / f"{name}.yaml"
    if not f.is_file():
        raise GFCError(f"unknown task {name!r} (available: {', '.join(task_names())})")
    return Path(str(f))
