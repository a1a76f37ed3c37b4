"""Command-line value types refuse bad values with a message naming what was expected."""

from __future__ import annotations

import argparse

import pytest

from trainer import arg_types as at


@pytest.mark.parametrize(
    ("fn", "text", "expected"),
    [
        (at.positive_float, "2.5", 2.5),
        (at.non_negative_float, "0", 0.0),
        (at.non_negative_int, "0", 0),
        (at.positive_int, "3", 3),
        (at.seed_list, "0, 1,2", [0, 1, 2]),
    ],
)
def test_good_values(fn: object, text: str, expected: object) -> None:
    assert callable(fn) and fn(text) == expected


@pytest.mark.parametrize(
    ("fn", "text", "message"),
    [
        (at.positive_float, "0", "above 0"),
        (at.positive_float, "nan", "finite"),
        (at.positive_float, "inf", "finite"),
        (at.positive_float, "abc", "a number"),
        (at.non_negative_float, "-1", "0 or more"),
        (at.non_negative_int, "-1", "0 or more"),
        (at.non_negative_int, "1.5", "an integer"),
        (at.positive_int, "0", "1 or more"),
        (at.seed_list, "", "seeds like"),
        (at.seed_list, "1,,2", "seeds like"),
        (at.seed_list, "abc", "an integer"),
        (at.seed_list, "0,-1", "0 or more"),
    ],
)
def test_bad_values_name_what_was_expected(fn: object, text: str, message: str) -> None:
    assert callable(fn)
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        fn(text)


def test_argparse_names_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="dojo x")
    parser.add_argument("--seed", type=at.non_negative_int, default=0)
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--seed", "-1"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --seed: expected an integer of 0 or more, got '-1'" in err
