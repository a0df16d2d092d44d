"""Participant information: the protocol's fields, from command-line options or a PsychoPy dialog.

Only a pseudonymous id (matching the protocol's ``id_pattern``) identifies a participant; no name is ever
asked for or stored. Values are checked against the protocol's allowed values either way.
"""

from __future__ import annotations

import re

from morphlab.errors import InputError
from morphlab.experiment.protocol import Protocol


def check_id(protocol: Protocol, participant: str, source: str = "--participant") -> str:
    """The participant id, or InputError when it does not match the protocol's pseudonymous pattern."""
    participant = participant.strip()
    if not re.fullmatch(protocol.id_pattern, participant):
        raise InputError(
            source,
            None,
            f"expected a pseudonymous id matching {protocol.id_pattern!r} (never a name), found {participant!r}",
        )
    return participant


def parse_info(protocol: Protocol, items: list[str]) -> dict[str, str]:
    """NAME=VALUE options (``--info group=expert``) -> unchecked values by field name."""
    names = [f.name for f in protocol.fields]
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name.strip() not in names:
            raise InputError("--info", None, f"expected NAME=VALUE with NAME one of {', '.join(names)}, found {item!r}")
        out[name.strip()] = value
    return out


def check_info(protocol: Protocol, values: dict[str, str], source: str = "--info") -> dict[str, str]:
    """Every field of the protocol checked (required present, allowed values): stored values by field name."""
    return {f.name: f.check(values.get(f.name, ""), source) for f in protocol.fields}


def missing(protocol: Protocol, values: dict[str, str]) -> list[str]:
    """Required fields without a value."""
    return [f.name for f in protocol.fields if f.required and not str(values.get(f.name, "")).strip()]


def ask(protocol: Protocol, participant: str, values: dict[str, str]) -> tuple[str, dict[str, str]] | None:
    """The PsychoPy dialog for the id (when not given) and the protocol's fields, prefilled.

    Returns the checked (id, values), or None when cancelled; a bad entry shows the dialog again with
    the message.
    """
    from psychopy import gui

    values = dict(values)
    error = ""
    while True:
        dlg = gui.Dlg(title=protocol.name)
        if error:
            dlg.addText(error, color="red")
        dlg.addField("participant", label="Participant id (pseudonym, never a name)", initial=participant)
        for f in protocol.fields:
            if f.kind == "choice":
                choices = list(f.choices) if f.required else ["", *f.choices]
                current = values.get(f.name, "")
                dlg.addField(f.name, label=f.label, choices=choices, initial=current if current in choices else "")
            else:
                dlg.addField(f.name, label=f.label, initial=values.get(f.name, ""))
        answer = dlg.show()
        if not dlg.OK:
            return None
        participant = str(answer["participant"])
        values = {f.name: str(answer[f.name]) for f in protocol.fields}
        try:
            return check_id(protocol, participant, "participant dialog"), check_info(
                protocol, values, "participant dialog"
            )
        except InputError as exc:
            error = str(exc)
