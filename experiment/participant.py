"""Participant information: the protocol's fields, from command-line options or a PsychoPy dialog.

Only a pseudonymous id (matching the protocol's ``id_pattern``) identifies a participant; no name is ever
asked for or stored. Values are checked against the protocol's allowed values either way. The dialog's
logic (its fields, what an answer means, what is wrong with it) is in plain functions; `ask` only shows it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from morphlab.errors import InputError
from morphlab.experiment.protocol import Protocol

CHOOSE = "(choose)"  # a choice field's first entry: nothing is chosen until the experimenter chooses
REQUIRED = " *"  # after a required field's label: PsychoPy's dialog says "fields marked with an asterisk"
ID_LABEL = "Participant id (pseudonym, never a name)"

# the character classes an id pattern is usually made of: (one, several, an example of k of them)
_LETTERS = ("letter", "letters", lambda k: ("PQRSTUVWXYZ" * k)[:k])
_DIGITS = ("digit", "digits", lambda k: "7".rjust(k, "0"))
_CLASSES = {
    "[A-Z]": ("capital letter", "capital letters", _LETTERS[2]),
    "[a-z]": ("lower-case letter", "lower-case letters", lambda k: _LETTERS[2](k).lower()),
    "[A-Za-z]": _LETTERS,
    "[a-zA-Z]": _LETTERS,
    "[0-9]": _DIGITS,
    r"\d": _DIGITS,
}
_PART = re.compile("(" + "|".join(map(re.escape, _CLASSES)) + r")(?:\{(\d+)(,?)(\d*)\}|([+*?]))?")
_WORDS = "no one two three four five six seven eight nine ten".split()


def _word(k: int) -> str:
    return _WORDS[k] if k < len(_WORDS) else str(k)


def describe_pattern(pattern: str) -> str | None:
    """An id pattern in words with an example ("one to three capital letters then two to four digits, e.g.
    P07"), or None when it is not a plain sequence of letter and digit runs."""
    body, parts, example = pattern.removeprefix("^").removesuffix("$"), [], ""
    pos = 0
    while pos < len(body):
        m = _PART.match(body, pos)
        if m is None:
            return None
        pos = m.end()
        one, many, sample = _CLASSES[m[1]]
        if m[5]:
            low, high = {"+": (1, None), "*": (0, None), "?": (0, 1)}[m[5]]
        elif m[2] is not None:
            low = int(m[2])
            high = (int(m[4]) if m[4] else None) if m[3] else low
        else:
            low = high = 1
        if (low, high) in ((1, 1), (0, 1)):
            parts.append(f"{'one' if low else 'an optional'} {one}")
        elif high is None:
            parts.append(
                f"{'one or more' if low == 1 else f'at least {_word(low)}' if low else 'any number of'} {many}"
            )
        elif low == high:
            parts.append(f"{_word(low)} {many}")
        else:
            parts.append(f"{f'{_word(low)} to' if low else 'up to'} {_word(high)} {many}")
        preferred = 2 if sample is _DIGITS[2] else 1  # P07 rather than P7
        example += sample(max(low, min(preferred, high if high is not None else preferred)))
    if not parts:
        return None
    return " then ".join(parts) + (f", e.g. {example}" if re.fullmatch(pattern, example) else "")


def id_hint(protocol: Protocol) -> str:
    """What an id looks like, in words: the protocol's ``id_hint``, else its pattern described."""
    return protocol.id_hint or describe_pattern(protocol.id_pattern) or f"an id matching {protocol.id_pattern}"


def check_id(protocol: Protocol, participant: str, source: str = "--participant") -> str:
    """The participant id, or InputError when it does not match the protocol's pseudonymous pattern."""
    participant = participant.strip()
    if not re.fullmatch(protocol.id_pattern, participant):
        raise InputError(
            source, None, f"expected a pseudonymous id (never a name): {id_hint(protocol)}, found {participant!r}"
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


@dataclass(frozen=True)
class DialogField:
    key: str  # "participant" or the protocol field's name
    label: str  # ends with REQUIRED when the field must be filled in
    initial: str
    choices: tuple[str, ...] | None = None  # a drop-down, CHOOSE first
    tip: str = ""


def dialog_fields(protocol: Protocol, participant: str, values: dict[str, str]) -> list[DialogField]:
    """The dialog's fields: the id, then the protocol's; required ones marked, no choice made in advance."""
    out = [DialogField("participant", ID_LABEL + REQUIRED, participant, tip=id_hint(protocol))]
    for f in protocol.fields:
        label, current = f.label + (REQUIRED if f.required else ""), str(values.get(f.name, ""))
        if f.kind == "choice":
            out.append(DialogField(f.name, label, current if current in f.choices else CHOOSE, (CHOOSE, *f.choices)))
        else:
            out.append(DialogField(f.name, label, current))
    return out


def read_dialog(protocol: Protocol, answer: dict) -> tuple[str, dict[str, str]]:
    """The dialog's answer -> (id, unchecked values by field name); an untouched choice is no value."""
    values = {f.name: str(answer.get(f.name, "")).strip() for f in protocol.fields}
    return str(answer.get("participant", "")).strip(), {k: "" if v == CHOOSE else v for k, v in values.items()}


def dialog_problems(protocol: Protocol, participant: str, values: dict[str, str]) -> list[str]:
    """What is wrong with a dialog's entries, one line per field, each naming the field by its label."""
    out = []
    if not re.fullmatch(protocol.id_pattern, participant):
        found = f", found {participant!r}" if participant else ""
        out.append(f"{ID_LABEL}: expected {id_hint(protocol)}{found}")
    for f in protocol.fields:
        try:
            f.check(values.get(f.name, ""), "participant dialog")
        except InputError as exc:
            chosen = f.kind == "choice" and not values.get(f.name)
            out.append(f"{f.label}: {'choose one of ' + ', '.join(f.choices) if chosen else exc.detail}")
    return out


def ask(protocol: Protocol, participant: str, values: dict[str, str]) -> tuple[str, dict[str, str]] | None:
    """The PsychoPy dialog for the id (when not given) and the protocol's fields.

    Returns the checked (id, values), or None when cancelled; a bad entry shows the dialog again with what
    was wrong, the entries kept.
    """
    from psychopy import gui

    problems: list[str] = []
    while True:
        dlg = gui.Dlg(title=protocol.name)
        if problems:
            dlg.addText("\n".join(problems), color="red")
        for f in dialog_fields(protocol, participant, values):
            dlg.addField(f.key, label=f.label, initial=f.initial, choices=f.choices, tip=f.tip)
        answer = dlg.show()
        if not dlg.OK:
            return None
        participant, values = read_dialog(protocol, answer)
        problems = dialog_problems(protocol, participant, values)
        if not problems:
            return check_id(protocol, participant, "participant dialog"), check_info(
                protocol, values, "participant dialog"
            )
