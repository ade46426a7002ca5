"""Tests of sdm_logic.cli: the parser, option parsing and bad input (exit 2, one line, no output).

Nothing here reads or simulates a study; the end-to-end runs are in the tests of the
commands' modules (test_pipeline, test_phantom, test_dicom, test_batch, test_validation).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from sdm_logic.cli import _parameters, build_parser, main
from sdm_logic.pipeline import SDMParameters
from sdm_logic.tagging import TagOptions

COMMANDS = ("phantom", "run", "dicom", "demo", "validate", "batch")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def _tree(root: Path) -> list[Path]:
    return sorted(root.rglob("*"))


def test_every_subcommand_is_registered_with_a_help_line(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert set(_subparsers(build_parser())) == set(COMMANDS)
    for command in COMMANDS:
        assert command in out


@pytest.mark.parametrize("command", COMMANDS)
def test_subcommand_help_lists_every_option(command, capsys):
    sub = _subparsers(build_parser())[command]
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: sdm {command}")
    options = [s for a in sub._actions for s in a.option_strings]
    assert options
    for option in options:
        assert option in out, f"sdm {command} --help does not list {option}"


def test_missing_subcommand_or_argument_is_a_usage_error(capsys):
    for argv in ([], ["run", "--sa", "a.nii.gz"], ["frobnicate"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
        assert "usage: sdm" in capsys.readouterr().err


def test_dense_spacing_option():
    args = ["run", "--sa", "a", "--labels", "b", "--out", "c"]
    parse = build_parser().parse_args
    assert _parameters(parse(args)).dense_spacing == SDMParameters().dense_spacing == "auto"
    assert _parameters(parse([*args, "--dense-spacing", "auto"])).dense_spacing == "auto"
    assert _parameters(parse([*args, "--dense-spacing", "none"])).dense_spacing is None
    assert _parameters(parse([*args, "--dense-spacing", "0.2"])).dense_spacing == 0.2


def test_solver_and_tag_options_reach_the_parameters():
    args = ["run", "--sa", "a", "--labels", "b", "--out", "c", "--method", "ldm", "--lam", "3",
            "--gamma", "0.01", "--group", "--tag-spacing", "0.7", "--tag-angles", "0,90"]
    params = _parameters(build_parser().parse_args(args))
    assert (params.method, params.lam, params.gamma, params.group) == ("ldm", 3.0, 0.01, True)
    assert params.tags == TagOptions(spacing=0.7, angles=(0.0, 90.0))
    assert params.tracking == SDMParameters().tracking  # no tracking option on the CLI
    defaults = _parameters(build_parser().parse_args(args[:7]))
    assert defaults == SDMParameters()


def _bad_run(tmp: Path) -> dict[str, tuple[list[str], str]]:
    missing = str(tmp / "missing.nii.gz")
    base = ["run", "--sa", missing, "--labels", missing, "--out", str(tmp / "out")]
    return {
        "missing image": (base, "missing.nii.gz: file or folder does not exist"),
        "dense spacing word": ([*base, "--dense-spacing", "fine"], "--dense-spacing"),
        "dense spacing negative": ([*base, "--dense-spacing", "-1"], "dense_spacing must be"),
        "lam": ([*base, "--lam", "-1"], "lam must be"),
        "gamma": ([*base, "--gamma", "nan"], "gamma must be"),
        "rv insertion": ([*base, "--rv-insertion", "1,2"], "--rv-insertion"),
        "tag angles": ([*base, "--tag-angles", "SA:north"], "SA:north"),
        "tag spacing": ([*base, "--tag-spacing", "0"], "tag spacing"),
        "sa series": ([*base, "--sa-series", ","], "--sa-series"),
    }


def _bad_phantom(tmp: Path) -> dict[str, tuple[list[str], str]]:
    (tmp / "full").mkdir()
    (tmp / "full" / "keep.txt").write_text("x")
    out = ["--out", str(tmp / "out")]
    return {
        "fraction without cohort": (["phantom", *out, "--infarct-fraction", "0.5"],
                                    "--infarct-fraction"),
        "cohort with preview": (["phantom", *out, "--cohort", "2", "--preview"], "--preview"),
        "cohort with dicom": (["phantom", *out, "--cohort", "2", "--dicom"], "--dicom"),
        "not empty": (["phantom", "--out", str(tmp / "full")], "not empty"),
    }


def _bad_dicom(tmp: Path) -> dict[str, tuple[list[str], str]]:
    (tmp / "empty").mkdir()
    (tmp / "text").mkdir()
    (tmp / "text" / "notes.txt").write_text("not DICOM")
    out = ["--out", str(tmp / "out")]
    return {
        "no folder": (["dicom", str(tmp / "nowhere"), *out], "nowhere: not a folder"),
        "empty folder": (["dicom", str(tmp / "empty"), *out], "empty: no DICOM images"),
        "no DICOM file": (["dicom", str(tmp / "text"), *out], "text: no DICOM images"),
        "sa series": (["dicom", str(tmp / "empty"), "--sa-series", ",", *out], "--sa-series"),
    }


@pytest.mark.parametrize("cases", [_bad_run, _bad_phantom, _bad_dicom],
                         ids=["run", "phantom", "dicom"])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, cases):
    for case, (argv, names) in cases(tmp_path).items():
        before = _tree(tmp_path)
        rc = main(argv)
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert rc == 2, (case, captured.err)
        assert len(lines) == 1, (case, lines)
        assert lines[0].startswith(f"sdm {argv[0]}: error: "), (case, lines)
        assert names in lines[0], (case, lines)
        assert "Traceback" not in captured.err and captured.out == "", case
        assert _tree(tmp_path) == before, f"{case}: {set(_tree(tmp_path)) - set(before)}"
