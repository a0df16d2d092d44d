"""One declarative schema for every study file: a typed model per format, their JSON Schemas, and their kinds.

Formats (kinds): ``morph`` (a morph protocol's [morph] table), ``stimuli`` (a stimulus-set protocol: [morph],
[stimuli], [render], [[stimulus]]), ``session`` (a session protocol), ``plan`` (an analysis plan),
``segmentation`` (a segmentation file). A file's kind is known by its tables (`kind_of`); the models
(`document_model`) are pydantic v2 models built on `morphlab.schema.core`, which turns their errors into one-line
InputErrors. The exported JSON Schemas lie in protocols/schemas/ (`morphlab protocol schema KIND`), and every
shipped protocol names its own in a ``#:schema`` line (Taplo / Even Better TOML).

The models of a kind load on first use: a kind's model imports the constants of the module that reads it.
"""

from __future__ import annotations

import difflib
import importlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from morphlab.errors import InputError


@dataclass(frozen=True)
class Kind:
    """One format: its name, model, title, and the tables that mark a file as one of its kind."""

    name: str
    module: str
    model: str
    title: str
    tables: tuple[str, ...]


# in the order a file's tables are tried: a set protocol has [morph] too
KINDS = {
    k.name: k
    for k in (
        Kind("session", "morphlab.schema.session", "SessionDocument", "morphlab session protocol", ("session",)),
        Kind("plan", "morphlab.schema.plan", "PlanDocument", "morphlab analysis plan", ("plan", "anova")),
        Kind("segmentation", "morphlab.schema.segmentation", "SegmentationDocument", "morphlab segmentation file",
             ("segmentation",)),
        Kind("stimuli", "morphlab.schema.stimuli", "StimuliDocument", "morphlab stimulus-set protocol",
             ("stimuli", "render", "stimulus")),
        Kind("morph", "morphlab.schema.morph", "MorphDocument", "morphlab morph protocol", ("morph",)),
    )
}  # fmt: skip


def document_model(kind: str) -> Any:
    """The model of a whole file of this kind (e.g. ``document_model("plan")`` is PlanDocument)."""
    k = KINDS[kind]
    return getattr(importlib.import_module(k.module), k.model)


def kind_of(doc: dict[str, Any], source: str | Path) -> str:
    """A study file's kind, by its tables; InputError naming the file when it has none of them."""
    for kind in KINDS.values():
        if any(t in doc for t in kind.tables):
            return kind.name
    tables = [t for k in KINDS.values() for t in k.tables]
    near = next((m for key in doc for m in difflib.get_close_matches(str(key), tables, n=1)), None)
    found = f"found {', '.join(map(repr, list(doc)[:8]))}" if doc else "found an empty file"
    hint = f" (did you mean [{near}]?)" if near else ""
    raise InputError(
        source,
        None,
        f"expected a study file with a [session], [plan], [segmentation], [stimuli] or [morph] table, {found}{hint}",
    )


def json_schema_of(kind: str) -> dict[str, Any]:
    """The JSON Schema of a kind's files."""
    from morphlab.schema.core import json_schema

    return json_schema(document_model(kind), KINDS[kind].title)


def schema_text(kind: str) -> str:
    """The JSON Schema of a kind as written to protocols/schemas/<kind>.schema.json."""
    return json.dumps(json_schema_of(kind), indent=2, ensure_ascii=False) + "\n"
