"""The console command: every job and subcommand has help with an example; the demo runs the chain."""

import numpy as np
import pandas as pd
import pytest

from morphlab.cli import main
from morphlab.stimuli.core.motion import forward_kinematics
from morphlab.stimuli.example import builtin_prototypes
from morphlab.stimuli.io.bvh import read_bvh
from morphlab.stimuli.morph.methods import METHODS


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["stimuli"],
        ["stimuli", "morph"],
        ["stimuli", "validate"],
        ["stimuli", "build"],
        ["stimuli", "render"],
        ["stimuli", "preview"],
        ["session"],
        ["session", "run"],
        ["session", "export"],
        ["session", "merge"],
        ["session", "status"],
        ["session", "orders"],
        ["session", "serve"],
        ["session", "export-web"],
        ["session", "import-jatos"],
        ["session", "web-participant"],
        ["data"],
        ["data", "list"],
        ["data", "fetch"],
        ["protocol"],
        ["protocol", "check"],
        ["protocol", "schema"],
        ["analyze"],
        ["demo"],
    ],
)
def test_help_says_what_and_shows_an_example(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv + ["--help"])
    assert exit_.value.code == 0
    assert "example: morphlab" in capsys.readouterr().out


@pytest.mark.slow  # the whole demo, movies included
def test_demo_runs_the_chain_and_its_bvh_loads_back(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    walk = builtin_prototypes()["walk"]
    back = read_bvh(tmp_path / "motions" / "loco_walk.bvh")
    assert back.n_frames == walk.n_frames and back.fps == pytest.approx(walk.fps)
    np.testing.assert_allclose(forward_kinematics(back).positions, forward_kinematics(walk).positions, atol=1e-6)
    table = pd.read_csv(tmp_path / "validation.csv")
    assert set(table["stimulus"]) == {"loco_walk", "loco_limp"} | {f"loco_{m}" for m in METHODS}
    for m in METHODS:
        assert (tmp_path / "motions" / f"loco_{m}.bvh").is_file()
    # the report analysed the simulated observers against these metrics
    report = (tmp_path / "analysis" / "report.html").read_text()
    assert "SIMULATED" in report and "skating_ratio" in report
    assert "SIMULATED" in capsys.readouterr().out
