"""Config dataclasses: CLI options built from them share the API's defaults; JSON round trip; errors."""

from __future__ import annotations

import argparse
import enum
from dataclasses import dataclass
from pathlib import Path

import pytest

from mucaslam.core.config import add_arguments, build, from_jsonable, from_namespace, opt, to_jsonable
from mucaslam.core.errors import ConfigError


class Colour(enum.Enum):
    GREY = "grey"
    RGB = "rgb"


@dataclass(frozen=True)
class Example:
    """A config with one field of each kind the CLI builder handles."""

    count: int = opt(3, "how many")
    ratio: float | None = opt(None, "a ratio; 100% means all")
    colour: Colour = opt(Colour.GREY, "colour mode")
    names: tuple[str, ...] = opt(("a", "b"), "names")
    out: Path | None = opt(None, "output path")
    fast: bool = opt(True, "go fast")
    hidden: int = opt(7, "not on the command line", cli=False)


def _parse(argv: list[str]) -> Example:
    parser = argparse.ArgumentParser()
    add_arguments(parser, Example)
    return from_namespace(Example, parser.parse_args(argv))


def test_cli_defaults_equal_api_defaults() -> None:
    assert _parse([]) == Example()


def test_cli_values_are_coerced() -> None:
    cfg = _parse(["--count", "5", "--ratio", "0.5", "--colour", "rgb", "--names", "x", "--names", "y", "z",
                  "--out", "o.txt", "--no-fast"])
    assert cfg == Example(count=5, ratio=0.5, colour=Colour.RGB, names=("x", "y", "z"), out=Path("o.txt"), fast=False)
    assert _parse(["--ratio", "none"]).ratio is None


def test_cli_hides_non_cli_fields_and_rejects_bad_choices(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser, Example)
    assert "--hidden" not in parser.format_help()
    assert "100%" in parser.format_help()  # a % in help text must not break argparse
    with pytest.raises(SystemExit):
        parser.parse_args(["--colour", "purple"])
    assert "purple" in capsys.readouterr().err


def test_json_round_trip_and_errors() -> None:
    cfg = Example(count=9, colour=Colour.RGB, names=("q",), out=Path("x"))
    data = to_jsonable(cfg)
    assert data["colour"] == "rgb" and data["names"] == ["q"] and data["out"] == "x"
    assert from_jsonable(Example, data) == cfg
    with pytest.raises(ConfigError, match="unknown Example option"):
        build(Example, {"cout": 1})
    with pytest.raises(ConfigError, match="choose one of"):
        build(Example, {"colour": "purple"})
    with pytest.raises(ConfigError, match=r"Example\.count"):
        build(Example, {"count": "many"})


@dataclass(frozen=True)
class Renamed:
    """A config whose fields were renamed: the old spellings still work, hidden, and read back."""

    dataset: Path = opt(Path("."), "input", was=("data",))
    out: Path = opt(Path("x.json"), "output", flag=("-o", "--out"), aliases=("--json",), was=("json_path",))
    overwrite: bool = opt(False, "redo", aliases=("--force",), was=("force",))


def test_renamed_fields_keep_their_old_flags_hidden_and_read_back() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser, Renamed)
    for argv in (["-o", "a.json", "--overwrite"], ["--out", "a.json", "--overwrite"], ["--json", "a.json", "--force"]):
        assert from_namespace(Renamed, parser.parse_args(argv)) == Renamed(out=Path("a.json"), overwrite=True)
    shown = parser.format_help()
    assert "-o OUT, --out OUT" in shown and "--overwrite" in shown
    assert "--json" not in shown and "--force" not in shown  # the old spellings work but are not advertised
    old = {"data": "d", "json_path": "o.json", "force": True}  # a config stored before the rename
    assert build(Renamed, old) == Renamed(dataset=Path("d"), out=Path("o.json"), overwrite=True)
    assert build(Renamed, {"data": "old", "dataset": "new"}).dataset == Path("new")  # the current name wins
