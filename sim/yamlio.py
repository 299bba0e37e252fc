"""Load a YAML file into a pydantic model, turning any problem into one line: file, field, what."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from typing import TypeVar

import pydantic

from digitize.errors import MustaksheefError
from digitize.yamlio import load_yaml

M = TypeVar("M", bound=pydantic.BaseModel)


def field_path(loc: tuple) -> str:
    """pydantic's ('walls', 3, 1) as 'walls[3][1]'."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def message(exc: pydantic.ValidationError) -> str:
    """The first problem's message, without pydantic's 'Value error, ' before it; a value
    that is not one of a field's words as "'x' is not one of a, b", as the CLI's own checks
    word it."""
    error = exc.errors()[0]
    words = re.findall(r"'([^']*)'", error.get("ctx", {}).get("expected", ""))
    if error["type"] == "literal_error" and words:
        return f"{error['input']!r} is not one of {', '.join(words)}"
    return error["msg"].removeprefix("Value error, ")


def describe(exc: pydantic.ValidationError, within: str = "") -> str:
    """The first problem of a validation error as 'field: message'; `within`: the section of
    a file the validated mapping was ('sim.dt: ...', or 'sim: ...' for the section itself)."""
    loc = exc.errors()[0]["loc"]
    where = field_path(loc) if loc or not within else ""
    where = ".".join(part for part in (within, where) if part)
    return f"{where}: {message(exc)}"


def load_mapping(path: str | os.PathLike, error: type[MustaksheefError], *,
                 empty_ok: bool = False) -> dict:
    """The file's mapping of fields; with `empty_ok`, an empty file (or only comments) is the
    empty mapping."""
    raw = load_yaml(path, error)
    if raw is None and empty_ok:
        raw = {}
    if raw is None:
        raise error(f"{path}: the file is empty (expected a mapping of fields)")
    if not isinstance(raw, dict):
        raise error(f"{path}: expected a mapping of fields, got {type(raw).__name__}")
    return raw


def as_model(raw, model: type[M], error: type[MustaksheefError], path: str | os.PathLike,
             within: str = "") -> M:
    """`raw` (a file's mapping, or its section `within`) validated as `model`; a problem
    raises `error` naming the file and the field."""
    try:
        return model.model_validate(raw)
    except pydantic.ValidationError as exc:
        raise error(f"{path}: {describe(exc, within)}") from None


def load_model(path: str | os.PathLike, model: type[M], error: type[MustaksheefError], *,
               prepare: Callable[[dict], dict] | None = None, empty_ok: bool = False) -> M:
    """The file's mapping, through `prepare` if given (which raises `error` itself), as
    `model`; with `empty_ok`, an empty file (or only comments) is the empty mapping."""
    raw = load_mapping(path, error, empty_ok=empty_ok)
    if prepare is not None:
        raw = prepare(raw)
    return as_model(raw, model, error, path)
