"""The shared core of the study files' schemas: the base table model, field annotations, and `validate`.

Every table of a study file is a `Table` (a pydantic v2 model): strict types (no "5" for 5, no true for 1, no 2.5
for an integer; an integer is a number), finite numbers only, unknown keys refused. `validate` reads a TOML table
into a model and turns pydantic's ValidationError into one InputError: the file, the field path as the file
writes it (``blocks[1].scales[0].low``, ``exclude.rules[0].below``; an array entry with an ``id`` is labelled
with it: ``anova[0] (kata_skill).within``), what was expected and what was found, on one line. Unknown keys get
a did-you-mean and the list of known fields.

Cross-field rules are model validators that call `fail` with the field they concern; a field whose wording
matters says it with `Expect` (it replaces pydantic's messages for that field, unions included).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from inspect import isclass
from pathlib import Path
from types import UnionType
from typing import Annotated, Any, Literal, NoReturn, TypeVar, Union, get_args, get_origin

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    model_validator,
)
from pydantic_core import ErrorDetails, PydanticCustomError, core_schema

from morphlab.errors import InputError

STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)
JSON_SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"
MAX_FOUND = 60  # characters of a found value shown in a message
BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")  # a TOML bare key: written without quotes in a field path

M = TypeVar("M", bound=BaseModel)


@dataclass(frozen=True)
class Expect:
    """A field annotation: any value the field's type refuses is reported as "expected <what>, found <value>".

    ``note`` adds to the message what the value found would mean (e.g. the memory a step count would need).
    """

    what: str
    note: Callable[[Any], str] | None = None

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        inner = handler(source)

        def check(value: Any, validate: Callable[[Any], Any]) -> Any:
            try:
                return validate(value)
            except ValidationError as exc:
                note = self.note(value) if self.note else ""
                right_kind = not any(e["type"].endswith("_type") for e in exc.errors())  # found '' rather than text ''
                ctx = {"what": self.what, "note": note, "bare": right_kind}
                raise PydanticCustomError("expected", "expected {what}", ctx) from None

        return core_schema.no_info_wrap_validator_function(check, inner)


@dataclass(frozen=True)
class OneOf:
    """A field annotation: the value must be one of ``values`` (the JSON Schema's enum)."""

    values: tuple[str | int, ...]

    @property
    def what(self) -> str:
        return "one of " + ", ".join(map(str, self.values))

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        inner = handler(source)

        def check(value: Any, validate: Callable[[Any], Any]) -> Any:
            try:
                checked = validate(value)
            except ValidationError:
                checked = None
            if checked is None or checked not in self.values:
                ctx = {"what": self.what, "note": "", "bare": checked is not None}
                raise PydanticCustomError("expected", "expected {what}", ctx)
            return checked

        return core_schema.no_info_wrap_validator_function(check, inner)

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: Any) -> dict[str, Any]:
        return {**handler(schema), "enum": list(self.values)}


@dataclass(frozen=True)
class Range:
    """A field annotation: a number (or integer) from ``lo`` to ``hi`` (inclusive; ``lo`` excluded with
    ``open_lo``); ``what`` words the expectation where it says more than the bounds (e.g. "a refresh rate")."""

    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False
    what: str = ""

    def expected(self, integer: bool) -> str:
        kind = self.what or ("an integer" if integer else "a number")
        low = f"> {self.lo:g}" if self.open_lo else f">= {self.lo:g}"
        bounds = [b for b in (low if self.lo > -math.inf else "", f"<= {self.hi:g}" if self.hi < math.inf else "") if b]
        return f"{kind} {' and '.join(bounds)}".strip()

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        inner = handler(source)
        what = self.expected(source is int)

        def check(value: Any, validate: Callable[[Any], Any]) -> Any:
            try:
                checked = validate(value)
            except ValidationError:
                checked = None
            inside = checked is not None and (checked > self.lo if self.open_lo else checked >= self.lo)
            if not inside or checked > self.hi:
                raise PydanticCustomError("expected", "expected {what}", {"what": what, "note": "", "bare": False})
            return checked

        return core_schema.no_info_wrap_validator_function(check, inner)

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: Any) -> dict[str, Any]:
        out: dict[str, Any] = handler(schema)
        if self.lo > -math.inf:
            out["exclusiveMinimum" if self.open_lo else "minimum"] = self.lo
        if self.hi < math.inf:
            out["maximum"] = self.hi
        return out


@dataclass(frozen=True)
class ArrayOfTables:
    """A field annotation for an array of tables (``[[name]]``): a single ``[name]`` table gets its own message."""

    noun: str = "entry"

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        def check(value: Any) -> Any:
            if isinstance(value, dict):
                raise PydanticCustomError("single_table", "a single table", {"noun": self.noun})
            return value

        return core_schema.no_info_before_validator_function(check, handler(source))


@dataclass(frozen=True)
class Distinct:
    """A field annotation for a list without repeats (compared as text); the second of two is named."""

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        def check(values: list[Any]) -> list[Any]:
            seen = [str(v) for v in values]
            for i, v in enumerate(seen):
                if v in seen[:i]:
                    fail(f"expected distinct entries, found {values[i]!r} twice", i)
            return values

        return core_schema.no_info_after_validator_function(check, handler(source))


def fail(message: str, *at: str | int) -> NoReturn:
    """Refuse a table in a model validator: ``message`` for the field ``at`` (a path below the table)."""
    raise PydanticCustomError("rule", "{message}", {"message": message, "at": at})


Text = Annotated[str, Field(pattern=r"\S"), Expect("a non-empty text")]
Names = Annotated[list[Text], Distinct()]  # distinct non-empty texts: factor names, ids, keywords


class Table(BaseModel):
    """A TOML table: strict types, finite numbers, unknown keys refused with a did-you-mean."""

    model_config = STRICT

    @model_validator(mode="wrap")
    @classmethod
    def _keys(cls, data: Any, handler: Callable[[Any], Any]) -> Any:
        if not isinstance(data, dict):
            raise PydanticCustomError("expected", "expected a table", {"what": "a table", "note": "", "bare": False})
        known = {info.alias or name: info for name, info in cls.model_fields.items()}
        for key in data:
            if key not in known:
                near = difflib.get_close_matches(str(key), list(known), n=1)
                raise PydanticCustomError(
                    "unknown_field",
                    "unknown field",
                    {"key": key, "near": near[0] if near else "", "known": list(known)},
                )
        for key, info in known.items():
            if info.is_required() and key not in data:
                what = describe(info.annotation, info.metadata)
                ctx = {"key": key, "what": what, "about": info.description or ""}
                raise PydanticCustomError("missing_field", "missing", ctx)
        return handler(data)


_PLURALS = {"text": "texts", "a non-empty text": "non-empty texts", "an integer": "integers", "a number": "numbers",
            "a table": "tables", "a list": "lists", "true or false": "true or false values"}  # fmt: skip


def describe(annotation: Any, metadata: Sequence[Any] = ()) -> str:
    """What a field of this annotation takes, in words ("an integer", "a list", "a table", ...)."""
    said = next((m for m in metadata if isinstance(m, Expect | OneOf)), None)
    if said is not None:
        return said.what
    bounds = next((m for m in metadata if isinstance(m, Range)), None)
    if bounds is not None:
        return bounds.expected(annotation is int)
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Annotated:
        return describe(args[0], args[1:])
    if origin in (Union, UnionType):
        return " or ".join(describe(a) for a in args if a is not type(None))
    if origin is Literal:
        return "one of " + ", ".join(map(str, args))
    if origin in (list, tuple):
        item = describe(args[0]) if args else ""
        return "a list of " + _PLURALS[item] if item in _PLURALS else "a list"
    if origin is dict or (isclass(annotation) and issubclass(annotation, BaseModel)):
        return "a table"
    return {str: "text", int: "an integer", float: "a number", bool: "true or false"}.get(annotation, "a value")


def found(value: Any) -> str:
    """A value as a message shows it: its kind and, shortened, the value (on one line)."""
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        text = repr(value if len(value) <= MAX_FOUND else value[:MAX_FOUND] + "...")
        return f"text {text}"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, dict):
        return f"a table ({', '.join(map(str, list(value)[:8]))})" if value else "an empty table"
    if isinstance(value, list):
        if not value:
            return "an empty list"
        text = json.dumps(value, ensure_ascii=False, default=str)
        return f"the list {text if len(text) <= MAX_FOUND else text[:MAX_FOUND] + '...'}"
    return f"{type(value).__name__} {str(value)[:MAX_FOUND]!r}"


def _steps(loc: Sequence[str | int], data: Any) -> list[str | int]:
    """The places in the file that a pydantic location passes: it also names the member of a union it tried
    ("int", "literal['average']"), which is no place in the file."""
    steps: list[str | int] = []
    node = data
    for i, step in enumerate(loc):
        if isinstance(step, int) and isinstance(node, list):
            steps.append(step)
            node = node[step] if 0 <= step < len(node) else None
        elif isinstance(step, str) and isinstance(node, dict) and (step in node or i == len(loc) - 1):
            steps.append(step)
            node = node.get(step)
    return steps


def field_path(steps: Sequence[str | int], data: Any = None, prefix: str = "") -> str:
    """A field's path as the file writes it: keys joined by dots (quoted where TOML quotes them), array indices
    in brackets, each array entry with a text ``id`` labelled with it: ``anova[0] (kata_skill).within``."""
    out, node = prefix, data
    for step in steps:
        if isinstance(step, int):
            out += f"[{step}]"
            node = node[step] if isinstance(node, list) and 0 <= step < len(node) else None
            label = node.get("id") if isinstance(node, dict) else None
            if isinstance(label, str) and label.strip():
                out += f" ({label if label.isprintable() and len(label) <= MAX_FOUND else found(label)})"
        else:
            key = step if BARE_KEY.fullmatch(step) else json.dumps(step, ensure_ascii=False)
            out += f".{key}" if out else key
            node = node.get(step) if isinstance(node, dict) else None
    return out


# pydantic's error types of a value of the wrong kind, and what the field expected
_KINDS = {"int_type": "an integer", "float_type": "a number", "string_type": "text", "bool_type": "true or false",
          "list_type": "a list", "dict_type": "a table", "finite_number": "a finite number"}  # fmt: skip


def _detail(error: ErrorDetails, path: str) -> str:
    """The message of one pydantic error (what was expected, what was found)."""
    kind, ctx, value = error["type"], error.get("ctx") or {}, error.get("input")
    if kind == "expected":
        shown = repr(value) if ctx["bare"] and isinstance(value, str) else found(value)
        return f"expected {ctx['what']}, found {shown}{ctx['note']}"
    if kind == "rule":
        return str(ctx["message"])
    if kind == "unknown_field":
        near = f" (did you mean {ctx['near']!r}?)" if ctx["near"] else ""
        return f"unknown field{near}; expected one of {', '.join(ctx['known'])}"
    if kind == "missing_field":
        return f"missing required field ({ctx['what']})" + (f": {ctx['about']}" if ctx["about"] else "")
    if kind == "single_table":
        return f"expected [[{path}]] tables (double brackets, one per {ctx['noun']}), found a single [{path}] table"
    if kind in _KINDS:
        return f"expected {_KINDS[kind]}, found {found(value)}"
    if kind in ("too_short", "too_long"):
        n = ctx["min_length" if kind == "too_short" else "max_length"]
        entries = "one entry" if n == 1 else f"{n} entries"
        return f"expected at {'least' if kind == 'too_short' else 'most'} {entries}, found {found(value)}"
    return f"{error['msg'][0].lower()}{error['msg'][1:]}, found {found(value)}"  # a constraint without Expect


def input_error(exc: ValidationError, data: Any, source: str | Path, prefix: str = "") -> InputError:
    """pydantic's first error as morphlab's InputError: the field path in the file, expected and found."""
    error = exc.errors(include_url=False)[0]
    ctx = error.get("ctx") or {}
    steps = _steps(error["loc"], data)
    steps += [ctx["key"]] if "key" in ctx else list(ctx.get("at", ()))
    path = field_path(steps, data, prefix)
    return InputError(source, path or None, _detail(error, path))


def validate(model: type[M], data: Any, source: str | Path, prefix: str = "") -> M:
    """Read a TOML table (as tomllib gives it) into ``model``.

    Parameters
    ----------
    model : type of Table
        The table's model.
    data : object
        The table's value.
    source : str or Path
        The file, for messages.
    prefix : str
        The table's path in the file (``"morph"``, ``"stimulus[2].render"``), put before every field path.

    Returns
    -------
    The model.

    Raises
    ------
    InputError
        For the first field the model refuses: the file, the field path, what was expected and what was found.
    """
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise input_error(exc, data, source, prefix) from None


def accepts(annotation: Any) -> Callable[[Any], bool]:
    """Whether a value passes ``annotation`` under the study files' strict rules (for a command-line option that
    sets the same field)."""
    adapter = TypeAdapter(annotation, config=ConfigDict(strict=True, allow_inf_nan=False))

    def check(value: Any) -> bool:
        try:
            adapter.validate_python(value)
        except ValidationError:
            return False
        return True

    return check


def json_schema(model: type[BaseModel], title: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a study file's model, as editors with TOML schema support read it.

    TOML has no null: a field that may be absent is written absent, so ``null`` alternatives are left out.
    """
    schema = model.model_json_schema(by_alias=True, mode="validation")
    schema = _without_null(schema)
    schema["title"] = title
    return {"$schema": JSON_SCHEMA_DRAFT, **schema}


def _without_null(node: Any) -> Any:
    if isinstance(node, list):
        return [_without_null(n) for n in node]
    if not isinstance(node, dict):
        return node
    node = {k: _without_null(v) for k, v in node.items() if not (k == "default" and v is None)}
    options = node.get("anyOf")
    if options is not None:
        kept = [o for o in options if o != {"type": "null"}]
        if len(kept) == 1:
            node.pop("anyOf")
            node = {**kept[0], **node}
        else:
            node["anyOf"] = kept
    return node
