"""Read a YAML file, turning any problem into one line: file, line, what is wrong."""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from digitize.errors import MustaksheefError


def load_yaml(path: str | os.PathLike, error: type[MustaksheefError]) -> object:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or "not valid YAML"
        raise error(f"{path}: {where}invalid YAML: {problem}") from None
