"""Reading user files (TOML) field by field, with one-line errors naming the file and the field.

A `Table` wraps one TOML table.  Each `get` checks a field's type and range and
records the problem instead of raising, so that one run of `pathsync check`
reports every problem of a file; `finish()` adds unknown keys (with the nearest
known key, to catch typos) and raises `InputError` if anything was wrong.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from dataclasses import dataclass
from typing import Any

MAX_FILE_BYTES = 4 * 1024 * 1024


@dataclass(frozen=True)
class Problem:
    file: str
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: {self.message}" if self.field else f"{self.file}: {self.message}"


class InputError(ValueError):
    """A user file is malformed.  str() gives one line per problem: 'FILE: FIELD: what is wrong'."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file, turning every way it can be unreadable into an InputError."""
    name = os.fspath(path)
    try:
        with open(name, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise InputError([Problem(name, "", "no such file")]) from None
    except IsADirectoryError:
        raise InputError([Problem(name, "", "is a directory, not a file")]) from None
    except OSError as exc:
        raise InputError([Problem(name, "", f"cannot read: {exc.strerror}")]) from None
    if len(raw) > MAX_FILE_BYTES:
        raise InputError([Problem(name, "", f"file too large (over {MAX_FILE_BYTES} bytes)")])
    if b"\x00" in raw:
        raise InputError([Problem(name, "", "binary file, not TOML text")])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError([Problem(name, "", f"not UTF-8 text (byte {exc.start})")]) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError([Problem(name, "", f"invalid TOML: {exc}")]) from None
    except RecursionError:
        raise InputError([Problem(name, "", "invalid TOML: nested too deeply")]) from None


_MISSING = object()

def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value[:40]!r}"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


class Errors:
    def __init__(self, file: str) -> None:
        self.file = file
        self.problems: list[Problem] = []

    def add(self, field: str, message: str) -> None:
        self.problems.append(Problem(self.file, field, message))

    def raise_if_any(self) -> None:
        if self.problems:
            raise InputError(self.problems)


class Table:
    """One TOML table at `where` ('' for the file's top level)."""

    def __init__(self, data: Any, where: str, errors: Errors) -> None:
        self.where = where
        self.errors = errors
        self.ok = isinstance(data, dict)
        if not self.ok:
            errors.add(where, f"expected a table, got {_describe(data)}")
        self.data: dict[str, Any] = data if self.ok else {}
        self.used: set[str] = set()

    def field(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                self.errors.add(self.field(key), "missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _MISSING, *, positive: bool = False,
               nonnegative: bool = False) -> float:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        return self._check_number(self.field(key), value, positive=positive, nonnegative=nonnegative)

    def _check_number(self, field: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.errors.add(field, f"expected a number, got {_describe(value)}")
            return math.nan
        value = float(value)
        if not math.isfinite(value):
            self.errors.add(field, f"must be finite, got {value}")
        elif positive and value <= 0:
            self.errors.add(field, f"must be positive, got {value:g}")
        elif nonnegative and value < 0:
            self.errors.add(field, f"must not be negative, got {value:g}")
        return value

    def integer(self, key: str, default: Any = _MISSING, *, minimum: int | None = None) -> int:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            self.errors.add(self.field(key), f"expected an integer, got {_describe(value)}")
            return 0
        if minimum is not None and value < minimum:
            self.errors.add(self.field(key), f"must be at least {minimum}, got {value}")
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, str):
            self.errors.add(self.field(key), f"expected a string, got {_describe(value)}")
            return ""
        if choices is not None and value not in choices:
            self.errors.add(self.field(key), f"must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, bool):
            self.errors.add(self.field(key), f"expected a boolean, got {_describe(value)}")
            return False
        return value

    def vector(self, key: str, length: int, default: Any = _MISSING) -> tuple[float, ...]:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        field = self.field(key)
        if not isinstance(value, list) or len(value) != length:
            self.errors.add(field, f"expected an array of {length} numbers, got {_describe(value)}"
                            + (f" of length {len(value)}" if isinstance(value, list) else ""))
            return (math.nan,) * length
        return tuple(self._check_number(f"{field}[{i}]", x) for i, x in enumerate(value))

    def array(self, key: str, default: Any = _MISSING) -> list[Any]:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, list):
            self.errors.add(self.field(key), f"expected an array, got {_describe(value)}")
            return []
        return value

    def table(self, key: str, *, required: bool = True) -> "Table":
        """The sub-table at key; an empty one (and a 'missing' problem if required) when absent."""
        self.used.add(key)
        if key not in self.data:
            if required:
                self.errors.add(self.field(key), "missing")
            return Table({}, self.field(key), self.errors)
        return Table(self.data[key], self.field(key), self.errors)

    def check(self, key: str, condition: bool, message: str) -> None:
        if not condition:
            self.errors.add(self.field(key), message)

    def finish(self) -> None:
        """Report every key of this table that no reader asked for."""
        known = sorted(self.used)
        for key in self.data:
            if key in self.used:
                continue
            close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else f" (known keys: {', '.join(known)})" if known else ""
            self.errors.add(self.field(key), f"unknown key{hint}")
