"""The participant dialog: required fields marked with the asterisk PsychoPy's dialog speaks of, no choice made
in advance (an OK without choosing is refused naming the field), a bad id answered in words. The logic as plain
functions, then the real PsychoPy (Qt) dialog under Xvfb."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from morphlab.errors import InputError
from morphlab.experiment import participant as pt
from morphlab.experiment.protocol import read_protocol
from tests.session_harness import REPO, xdisplay  # noqa: F401  (a fixture)

pytestmark = pytest.mark.slow  # PsychoPy dialogs under Xvfb (not in the quick lane)

PAPER = REPO / "protocols" / "session_paper.toml"
HINT = "one to three capital letters then two to four digits, e.g. P07"


def _protocol(tmp_path, *edits: tuple[str, str]):
    text = PAPER.read_text(encoding="utf-8")
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "session.toml"
    path.write_text(text, encoding="utf-8")
    return read_protocol(path)


def test_required_fields_are_marked(tmp_path):
    """The id and every required field end with an asterisk; an optional field has none."""
    protocol = _protocol(
        tmp_path, ('choices = ["normal", "corrected to normal"]', 'choices = ["normal"]\nrequired = false')
    )
    fields = {f.key: f for f in pt.dialog_fields(protocol, "", {})}
    assert fields["participant"].label.endswith(" *") and fields["participant"].tip == HINT
    for f in protocol.fields:
        assert fields[f.name].label == f.label + (" *" if f.required else ""), f.name
    assert not fields["vision"].label.endswith("*") and fields["group"].label == "Observer group *"


def test_choices_start_unchosen_and_ok_without_choosing_is_refused():
    """Every drop-down starts on "(choose)"; accepting it untouched is no value, refused naming each field by
    its label; a value given before (--info) is kept."""
    protocol = read_protocol(PAPER)
    fields = pt.dialog_fields(protocol, "P07", {"sex": "male"})
    choices = [f for f in fields if f.choices is not None]
    assert [f.key for f in choices] == ["group", "martial_arts", "sex", "vision"]
    for f in choices:
        assert f.choices[0] == pt.CHOOSE and (f.initial == pt.CHOOSE) == (f.key != "sex")
    assert next(f for f in choices if f.key == "sex").initial == "male"
    untouched = {f.key: f.initial for f in fields} | {"martial_arts_years": "0", "age": "30"}
    pid, values = pt.read_dialog(protocol, untouched)
    assert pid == "P07" and values["group"] == "" and values["sex"] == "male"
    assert pt.dialog_problems(protocol, pid, values) == [
        "Observer group: choose one of naive, expert",
        "At least one year of martial-arts training: choose one of no, yes",
        "Vision: choose one of normal, corrected to normal",
    ]
    with pytest.raises(InputError, match="group: expected a value"):
        pt.check_info(protocol, values, "participant dialog")
    chosen = values | {"group": "expert", "martial_arts": "yes", "vision": "normal"}
    assert pt.dialog_problems(protocol, pid, chosen) == []


def test_bad_id_is_answered_in_words(tmp_path):
    """The protocol's id_hint, never the regular expression, for a bad id (dialog and --participant)."""
    protocol = read_protocol(PAPER)
    problems = pt.dialog_problems(protocol, "Anna Muster", {"age": "30", "martial_arts_years": "1"})
    assert problems[0] == f"{pt.ID_LABEL}: expected {HINT}, found 'Anna Muster'"
    with pytest.raises(InputError) as err:
        pt.check_id(protocol, "Anna Muster")
    assert str(err.value) == f"--participant: expected a pseudonymous id (never a name): {HINT}, found 'Anna Muster'"
    assert protocol.id_pattern not in str(err.value)
    # without an id_hint: the pattern described; a pattern that cannot be: named, never alone
    bare = _protocol(tmp_path, (f'id_hint = "{HINT}"', ""), ("{1,3}[0-9]{2,4}", "{2}[0-9]{3}"))
    assert bare.id_hint == "" and pt.id_hint(bare) == "two capital letters then three digits, e.g. PQ007"
    odd = _protocol(tmp_path, (f'id_hint = "{HINT}"', ""), ('"^[A-Z]{1,3}[0-9]{2,4}$"', '"^(lab|home)-[0-9]+$"'))
    assert pt.id_hint(odd) == "an id matching ^(lab|home)-[0-9]+$"


@pytest.mark.parametrize(
    "pattern, words",
    [
        (r"^[A-Z]{1,3}[0-9]{2,4}$", "one to three capital letters then two to four digits, e.g. P07"),
        (r"^[A-Za-z]{0,4}[0-9]{1,6}$", "up to four letters then one to six digits, e.g. P07"),
        (r"[a-z]{2}\d+", "two lower-case letters then one or more digits, e.g. pq07"),
        (r"[A-Z]?[0-9]{3}", "an optional capital letter then three digits, e.g. P007"),
        (r"\d*[A-Z]{2,}", "any number of digits then at least two capital letters, e.g. 07PQ"),
        (r"^S\d+$", None),
        (r"", None),
    ],
)
def test_describe_pattern(pattern, words):
    assert pt.describe_pattern(pattern) == words
    if words and "e.g." in words:
        assert re.fullmatch(pattern, words.rsplit(" ", 1)[-1])


def test_rating_page_texts_in_the_protocol(tmp_path):
    """texts.progress (default "Movie {k} of {n}", "" for none) and texts.practice_label; a progress text with
    another placeholder is refused naming the field."""
    protocol = read_protocol(REPO / "protocols" / "session_demo.toml")
    assert protocol.texts.progress.format(k=2, n=8) == "Movie 2 of 8" and protocol.texts.practice_label == "Practice"
    off = _protocol(tmp_path, ('progress = "Movie {k} of {n}"', 'progress = ""'))
    assert off.texts.progress == ""
    with pytest.raises(InputError, match=r"texts\.progress: expected a text with \{k\} and \{n\}"):
        _protocol(tmp_path, ('progress = "Movie {k} of {n}"', 'progress = "Movie {trial}"'))
    with pytest.raises(InputError, match=r"participant\.id_hint: expected text, found 7"):
        _protocol(tmp_path, (f'id_hint = "{HINT}"', "id_hint = 7"))


DIALOG = """
import sys
from psychopy.gui.qtgui import ensureQtApp
from PyQt6 import QtCore, QtWidgets
from morphlab.experiment.participant import ask
from morphlab.experiment.protocol import read_protocol

rounds = [  # what an experimenter does: OK without choosing (a bad id, a bad age), then everything right
    {"Participant id": "Anna", "Years of": "3", "Age": "7"},
    {"Participant id": "P42", "Age": "31", "Observer group": "expert", "At least": "yes", "Sex": "diverse",
     "Vision": "normal"},
]

def fill():
    for dlg in QtWidgets.QApplication.topLevelWidgets():
        if isinstance(dlg, QtWidgets.QDialog) and dlg.isVisible():
            print("labels:", repr([w.text() for w in dlg.findChildren(QtWidgets.QLabel)]), flush=True)
            combos = [e.currentText() for e in dlg.inputFields if isinstance(e, QtWidgets.QComboBox)]
            print("combos:", repr(combos), flush=True)
            typed = rounds.pop(0)
            for name, edit in zip(dlg.inputFieldNames, dlg.inputFields, strict=True):
                for start, text in typed.items():
                    if name.startswith(start):
                        if isinstance(edit, QtWidgets.QComboBox):
                            edit.setCurrentIndex(edit.findText(text))
                        else:
                            edit.setText(text)
                            edit.textEdited.emit(text)  # as if typed: the dialog reads its fields on edits
            dlg.accept()
            if rounds:
                QtCore.QTimer.singleShot(300, fill)
            return
    QtCore.QTimer.singleShot(100, fill)

ensureQtApp()  # the timer needs Qt's event loop
QtCore.QTimer.singleShot(300, fill)
print("result:", repr(ask(read_protocol(sys.argv[1]), "", {})))
"""


def test_participant_dialog(xdisplay, tmp_path):  # noqa: F811
    """The real dialog: asterisks on the required fields, drop-downs on "(choose)"; an OK without choosing comes
    back naming the unchosen fields, the id rule in words and the age's range; then the checked values."""
    done = subprocess.run([sys.executable, "-c", DIALOG, str(PAPER)], env=xdisplay, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = dict(line.split(": ", 1) for line in done.stdout.strip().splitlines() if ": " in line)
    out = [line.split(": ", 1) for line in done.stdout.strip().splitlines()]
    labels = [eval(v) for k, v in out if k == "labels"]  # noqa: S307  (our own reprs)
    combos = [eval(v) for k, v in out if k == "combos"]  # noqa: S307
    assert len(labels) == 2 and combos[0] == ["(choose)"] * 4
    assert "Participant id (pseudonym, never a name) *" in labels[0] and "Observer group *" in labels[0]
    assert any("asterisk" in t for t in labels[0])  # PsychoPy's own line, now true
    shown = "\n".join(labels[1])
    assert f"Participant id (pseudonym, never a name): expected {HINT}, found 'Anna'" in shown
    assert "Observer group: choose one of naive, expert" in shown and "Sex: choose one of" in shown
    assert "Age (years): expected a whole number 16..99, found '7'" in shown and "[A-Z]" not in shown
    pid, info = eval(lines["result"])  # noqa: S307
    assert pid == "P42" and info == {
        "group": "expert",
        "martial_arts": "yes",
        "martial_arts_years": "3",
        "age": "31",
        "sex": "diverse",
        "vision": "normal",
    }
