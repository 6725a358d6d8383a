"""Every `sdhs ...` command line in the README and docs/ is true to the command line: each option
it names is one of that command's options, each command exists, and the examples that are
complete (no placeholders) and end by themselves run as written and exit 0."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from sdhs.cli import main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
GROUPS = {"scenario", "fmu", "campaign"}  #: commands with subcommands (`sdhs scenario list`)
#: commands that serve until stopped, start processes, need earlier results or take minutes:
#: checked by their options only
LONG = {"monitor", "rig", "scu", "dcu", "hil", "restitution", "campaign", "fmu", "compare", "report", "export", "columns"}


def _command_lines() -> list[tuple[str, int, str]]:
    """(doc, line number, command) of each line in a fenced block that starts with `sdhs `
    (continuation lines ending in a backslash joined)."""
    out = []
    for doc in DOCS:
        in_block, pending, start = False, "", 0
        for i, line in enumerate(doc.read_text().splitlines(), 1):
            if line.lstrip().startswith("```"):
                in_block, pending = not in_block, ""
                continue
            if not in_block:
                continue
            s = line.strip().removeprefix("$ ")
            if pending:
                pending += " " + s.rstrip("\\").strip()
                if not s.endswith("\\"):
                    out.append((doc.name, start, pending))
                    pending = ""
                continue
            if s.startswith("sdhs ") and re.match(r"sdhs [a-z]", s):
                if s.endswith("\\"):
                    pending, start = s.rstrip("\\").strip(), i
                else:
                    out.append((doc.name, i, s))
        for m in re.finditer(r"`(sdhs [a-z][^`]*)`", doc.read_text()):  # inline examples, across lines too
            n = doc.read_text().count("\n", 0, m.start()) + 1
            out.append((doc.name, n, " ".join(m.group(1).split()).replace("\\|", "|")))
    return out


LINES = _command_lines()


def _words(cmd: str) -> list[str]:
    cmd = cmd.split("  (")[0].split(" #")[0]  # a trailing comment
    return shlex.split(cmd)[1:]


def _help(argv: list[str], capsys) -> str:
    capsys.readouterr()
    assert main([*argv, "--help"]) in (0, None), argv
    return capsys.readouterr().out


def test_the_docs_have_command_lines():
    assert len(LINES) >= 10, LINES
    assert {d for d, _, _ in LINES} >= {"README.md"}


@pytest.mark.parametrize("doc,line,cmd", LINES, ids=[f"{d}:{n}" for d, n, _ in LINES])
def test_each_documented_option_is_an_option_of_its_command(doc, line, cmd, capsys):
    words = _words(cmd)
    for alt in words[0].split("|"):  # `sdhs rig|scu|dcu ...`
        path = [alt]
        if alt in GROUPS and len(words) > 1 and re.fullmatch(r"[a-z]+", words[1]):
            path.append(words[1])
        text = " ".join(words)
        page = _help(path, capsys)
        opts = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", text))
        missing = sorted(o for o in opts if o not in page)
        assert not missing, f"{doc}:{line}: `{cmd}`: {missing} not options of `sdhs {' '.join(path)}`"


def _complete(cmd: str) -> bool:
    """A whole example, not a command named in prose (`sdhs run`, `sdhs stability --delay-ms`):
    no placeholders or alternatives, an argument after the command, no option left without value."""
    if re.search(r"[\[\]|]|\.\.\.|\b[A-Z][A-Z_]{2,}\b", cmd):
        return False
    w = _words(cmd)
    if w[0] in LONG or len(w) < 2 or w[-1].startswith("--") or w == ["scenario", "show"]:
        return False
    return True


COMPLETE = sorted({c: (d, n, c) for d, n, c in reversed(LINES) if _complete(c)}.values())


@pytest.mark.parametrize("doc,line,cmd", COMPLETE, ids=[f"{d}:{n}" for d, n, _ in COMPLETE])
def test_complete_examples_run_as_written(doc, line, cmd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # `sdhs run` writes results/NAME here
    assert main(_words(cmd)) == 0, f"{doc}:{line}: `{cmd}`"


def test_complete_examples_include_runs_and_presets():
    ran = {c for _, _, c in COMPLETE}
    assert {"sdhs scenario list", "sdhs run paper"} <= ran, sorted(ran)
