"""What a user of any Python command line expects: ``--version``,
``python -m facerelight``, an example in every command's ``--help`` and the
exit status documented."""

from __future__ import annotations

import argparse
import inspect
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import facerelight as fr
from facerelight import cli
from facerelight.cli import EXAMPLES, EXIT_STATUS, build_parser, main

ROOT = Path(__file__).resolve().parent.parent


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_version_is_the_packages() -> None:
    res = _run("-m", "facerelight", "--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"facerelight {fr.__version__}"


def test_python_dash_m_is_the_cli() -> None:
    res = _run("-m", "facerelight", "bench", "--frames", "0")
    assert res.returncode == 2
    assert res.stderr.strip().startswith("facerelight bench: error:"), res.stderr
    assert "--frames" in res.stderr


# -- --help: an example for every command, and the exit status -----------------


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _examples(help_text: str) -> list[str]:
    """The commands under ``example:``, continuation lines joined."""
    lines = help_text.split("\nexample:\n", 1)[1].split("\n\n", 1)[0].splitlines()
    out: list[str] = []
    for line in lines:
        if out and out[-1].endswith("\\"):
            out[-1] = out[-1][:-1] + " " + line.strip()
        else:
            out.append(line.strip())
    return out


def _parses(example: str) -> None:
    """``example`` is a facerelight command line that the parser accepts."""
    words = shlex.split(example)
    assert words[0] == "facerelight", example
    assert words[1] in _commands(), f"{example!r}: {words[1]!r} is not a command"
    if words[-1] in ("--help", "-h"):
        return
    args = build_parser().parse_args(words[1:])  # exits (SystemExit) when refused
    assert args.command == words[1]


def test_every_command_is_in_the_examples_table() -> None:
    assert set(EXAMPLES) == {"facerelight", *_commands()}


@pytest.mark.parametrize("command", ["", *sorted(EXAMPLES.keys() - {"facerelight"})])
def test_help_shows_examples_that_parse(command: str, capsys) -> None:
    argv = [command, "--help"] if command else ["--help"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "\nexample:\n" in text, text
    examples = _examples(text)
    assert examples, text
    for example in examples:
        _parses(example)
        if command:
            assert shlex.split(example)[1] == command, example
    # The exit status follows the examples.
    assert text.index("\nexample:\n") < text.index("\nexit status:\n")


def _documented_codes(text: str) -> set[int]:
    block = text.split("exit status:\n", 1)[1]
    return {int(m) for m in re.findall(r"^  (\d+)\s", block, re.M)}


def test_exit_status_lists_every_status_main_returns() -> None:
    """What ``main()`` can return (its ``return N`` lines, and 0) is what
    every --help and docs/cli.md list, and nothing else."""
    source = inspect.getsource(cli._run)
    returned = {int(n) for n in re.findall(r"return (\d+)\b", source)} | {0}
    assert returned == {0, 1, 2, 130, 141, 143}, returned
    assert _documented_codes(EXIT_STATUS) == returned
    page = (ROOT / "docs" / "cli.md").read_text()
    table = page.split("## Exit codes", 1)[1]
    assert {int(n) for n in re.findall(r"^\| (\d+) \|", table, re.M)} == returned


def test_the_examples_in_docs_cli_md_parse() -> None:
    page = (ROOT / "docs" / "cli.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", page, re.S)
    examples = [
        e for b in blocks for e in _examples("\nexample:\n" + b) if e.startswith("facerelight")
    ]
    assert len(examples) >= len(_commands()), examples
    assert {shlex.split(e)[1] for e in examples} >= set(_commands())
    for example in examples:
        _parses(example)


def test_bare_facerelight_shows_the_help(capsys) -> None:
    # Was: "facerelight: error: the following arguments are required: command", exit 2.
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: facerelight")
    for command in ("acquire", "render", "batch", "animate", "view"):
        assert command in out
    assert "``" not in out


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["render", "a.face", "--lihgts", "l.json", "-o", "x.png"], "facerelight render: error: "
         "unrecognized arguments: --lihgts l.json; did you mean --lights?"),
        (["bench", "--lightz"], "facerelight bench: error: unrecognized arguments: "
         "--lightz; did you mean --lights?"),
        (["render", "a.face", "--qqqq", "-o", "x.png"], "facerelight render: error: "
         "unrecognized arguments: --qqqq (see facerelight render --help)"),
    ],
)  # fmt: skip
def test_a_mistyped_flag_is_refused_by_its_command_with_the_nearest_flag(
    argv: list[str], said: str, capsys
) -> None:
    # Was: "facerelight: error: unrecognized arguments: --lihgts", no command, no suggestion.
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(said), err
