"""Option values that start with "-" and a digit on the stimuli commands' command line (stimuli/cli.py
SignedValues): read as values, through argparse's public interface only."""

from __future__ import annotations

import pytest

from morphlab.cli import build_parser


def _morph(*words: str):
    return build_parser().parse_args(["stimuli", "morph", *words])


@pytest.mark.parametrize(
    "words, field, value",
    [
        (["--weights", "-0.2,1.2"], "weights", "-0.2,1.2"),
        (["--weights=-0.2,1.2"], "weights", "-0.2,1.2"),
        (["--weigh", "-0.2,1.2"], "weights", "-0.2,1.2"),  # abbreviated, as argparse allows
        (["--ramp", "-0.2,1.2:1.2,-0.2"], "ramp", "-0.2,1.2:1.2,-0.2"),
        (["--weights", "-.5,1.5"], "weights", "-.5,1.5"),
        (["--fps", "-5"], "fps", -5.0),  # the option's type applies (its range is checked by the command)
        (["--steps", "-3"], "steps", -3),
        (["--", "-0.5,1.5"], "protocol", "-0.5,1.5"),  # after "--": a positional, left alone
        (["job.toml", "--weights", "-1,2", "--extrapolate"], "weights", "-1,2"),
    ],
)
def test_a_value_starting_with_a_minus_and_a_digit_is_the_option_value(words, field, value):
    assert getattr(_morph(*words), field) == value


def test_the_other_options_keep_their_meaning():
    args = _morph("job.toml", "--weights", "-1,2", "--extrapolate", "--method", "pca")
    assert (args.protocol, args.weights, args.extrapolate, args.method) == ("job.toml", "-1,2", True, "pca")


@pytest.mark.parametrize(
    "words, message",
    [
        (["--weights"], "argument --weights: expected one argument"),
        (["--weights", "--extrapolate"], "argument --weights: expected one argument"),  # an option is no value
        (["--weights", "-x"], "argument --weights: expected one argument"),
    ],
)
def test_a_missing_value_is_still_a_one_line_usage_error(words, message, capsys):
    with pytest.raises(SystemExit) as stop:
        _morph(*words)
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.splitlines() == [f"morphlab stimuli morph: error: {message} (see morphlab stimuli morph --help)"]
