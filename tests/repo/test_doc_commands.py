"""Every ``mucaslam VERB ...`` command shown in README.md and the guides (docs/*.md) names a real verb, and every
option it shows is one that verb's parser accepts (results pages record past runs and are not checked here)."""

from __future__ import annotations

import argparse
import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest

from mucaslam.cli.main import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
INLINE = re.compile(r"`(mucaslam [^`]+)`")
FENCE = re.compile(r"^```")


def shown_commands(text: str) -> Iterator[tuple[int, str]]:
    """``(line, command)`` for each ``mucaslam ...`` command in a code block or in inline code."""
    in_block = False
    for lineno, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line.strip()):
            in_block = not in_block
            continue
        if in_block:
            code = line.split(" # ")[0].strip()
            for part in re.split(r"\s*(?:&&|\|\||;|\|)\s*", code):
                part = re.sub(r"^(?:[A-Z_]+=\S+\s+)*", "", part)  # leading VAR=value assignments
                if part.startswith("mucaslam "):
                    yield lineno, part
        else:
            for code in INLINE.findall(line):
                yield lineno, code


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices.get(name)  # type: ignore[no-any-return]
    return None


def problems_of(command: str) -> list[str]:
    try:
        tokens = shlex.split(command.replace("\\\n", " "))
    except ValueError:
        tokens = command.split()
    words = [t for t in tokens[1:] if t != "--debug" and t != "-q"]
    if not words or words[0].startswith("-"):
        return []  # `mucaslam --help`, `mucaslam --version`
    verb = words[0]
    if verb.isupper():
        return []  # a placeholder: `mucaslam VERB --help`
    if verb not in COMMANDS:
        return [f"no verb {verb!r}"]
    parser = _subparser(build_parser([verb]), verb)
    assert parser is not None
    rest = words[1:]
    nested = _subparser(parser, rest[0]) if rest else None  # `vocab build`
    if nested is not None:
        parser, rest = nested, rest[1:]
    known = set(parser._option_string_actions)
    problems = []
    for token in rest:
        if not token.startswith("-") or re.match(r"^-\d", token) or token in ("-", "--", "..."):
            continue
        flag = token.split("=")[0].rstrip(".,;:")
        if flag.startswith("--[no-]"):
            flag = "--" + flag[len("--[no-]"):]
        if flag.rstrip(")]") not in known:
            problems.append(f"'mucaslam {verb}' has no option {flag}")
        elif parser._option_string_actions[flag.rstrip(")]")].nargs == argparse.REMAINDER:
            break  # what follows is another program's (`ros2 --ros-args -p ...` goes to rclpy)
    return problems


def _commands() -> list[tuple[str, str]]:
    found = []
    for page in PAGES:
        for lineno, command in shown_commands(page.read_text()):
            found.append((f"{page.relative_to(ROOT)}:{lineno}", command))
    return found


COMMANDS_SHOWN = _commands()


def test_the_docs_show_commands() -> None:
    verbs = {c.split()[1] for _, c in COMMANDS_SHOWN if len(c.split()) > 1}
    assert {"inspect", "convert", "label", "train", "select", "slam", "view", "fit"} <= verbs


@pytest.mark.parametrize(("where", "command"), COMMANDS_SHOWN, ids=[w for w, _ in COMMANDS_SHOWN])
def test_shown_command_options_exist(where: str, command: str) -> None:
    problems = problems_of(command)
    assert not problems, f"{where}: `{command}`: " + "; ".join(problems)


def test_the_check_finds_unknown_options() -> None:
    assert problems_of("mucaslam train data/ --no-such-option 3") == ["'mucaslam train' has no option --no-such-option"]
    assert problems_of("mucaslam vocab build data/ -o voc.txt") == []
    assert problems_of("mucaslam frobnicate data/") == ["no verb 'frobnicate'"]
