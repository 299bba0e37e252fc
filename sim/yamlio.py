"""Load a YAML file into a pydantic model, turning any problem into one line: file, field, what."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TypeVar

import pydantic
import yaml

from digitize.errors import MustaksheefError

M = TypeVar("M", bound=pydantic.BaseModel)


def field_path(loc: tuple) -> str:
    """pydantic's ('walls', 3, 1) as 'walls[3][1]'."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def describe(exc: pydantic.ValidationError) -> str:
    """The first problem of a validation error as 'field: message'."""
    err = exc.errors()[0]
    msg = err["msg"].removeprefix("Value error, ")
    return f"{field_path(err['loc'])}: {msg}"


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


def load_model(path: str | os.PathLike, model: type[M], error: type[MustaksheefError]) -> M:
    raw = load_yaml(path, error)
    if not isinstance(raw, dict):
        raise error(f"{path}: expected a mapping of fields, got {type(raw).__name__}")
    try:
        return model.model_validate(raw)
    except pydantic.ValidationError as exc:
        raise error(f"{path}: {describe(exc)}") from None
