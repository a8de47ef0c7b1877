"""``sph2vdb foam`` and ``convert --foam``: the options only; the work is the driver's."""

from __future__ import annotations

import argparse

import pytest

from sph2vdb.cli import foam as command
from sph2vdb.cli import main, run_foam_after_convert
from sph2vdb.cli.argtypes import non_negative_float, positive_float
from sph2vdb.foam import FoamSettings

UNITS = (" m", "m/s", " s", "1/s", "J/kg", "dimensionless", "fraction", " dp", "m/s^2",
         "relative")  # fmt: skip
NUMBER_TYPES = (positive_float, non_negative_float, float)


def parser():
    p = argparse.ArgumentParser(prog="sph2vdb foam")
    command.add_arguments(p)
    return p


def test_every_option_says_its_default_and_unit():
    checked = []
    for action in parser()._actions:
        if not action.option_strings or action.dest == "help":
            continue
        text = action.help or ""
        if action.nargs == 0:  # flags: off unless given
            continue
        if action.dest in ("output", "plot", "frames", "preset"):
            continue
        assert "default" in text, action.option_strings
        if action.type in NUMBER_TYPES:
            assert any(u in text for u in UNITS), (action.option_strings, text)
            checked.append(action.dest)
    # Every option that takes a number with a unit is checked (a renamed type would skip them).
    assert len(checked) == 23, checked


def test_options_become_settings():
    args = parser().parse_args(["in", "-o", "out", "--preset", "calm", "--kinetic", "1", "2",
                                "--lifetime", "0.5", "3", "--margin", "0.2", "--seed", "4",
                                "--domain", "0", "0", "0", "1", "1", "1"])  # fmt: skip
    settings = command.settings_from_args(args)
    assert settings == FoamSettings.from_preset(
        "calm", kinetic=(1.0, 2.0), thresholds="explicit", lifetime_min=0.5, lifetime_max=3.0,
        domain_margin=0.2, seed=4, domain=((0, 0, 0), (1, 1, 1)))  # fmt: skip
    with pytest.raises(SystemExit):
        parser().parse_args(["in", "-o", "x", "--k-d", "-1"])


def test_the_commands_call_the_driver(monkeypatch, tmp_path):
    calls = []

    def fake(input, output, settings, **options):
        calls.append((input, output, settings, options))
        return type("Summary", (), {"failures": []})()

    monkeypatch.setattr("sph2vdb.pipeline.foam.generate_foam", fake)
    assert main(["foam", "in", "-o", str(tmp_path), "--seed", "3", "--no-fog"]) == 0
    _, out, settings, options = calls[-1]
    assert out == str(tmp_path) and settings.seed == 3 and options["fog"] is False
    # convert --foam: the same frames, into the same folder, with the chosen preset
    args = argparse.Namespace(input="in", output="o", frames="1:3", foam_preset="violent",
                              keep_going=True)  # fmt: skip
    assert run_foam_after_convert(args) == 0
    _, out, settings, options = calls[-1]
    assert settings == FoamSettings.from_preset("violent")
    assert out == "o" and options == {"frames": "1:3", "keep_going": True, "cluster": None}
