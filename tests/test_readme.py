"""The README's examples run as written: its ``console`` and ``python`` blocks, in order, in one fresh folder, with
this environment's ``tactile-data`` on PATH, print what the README shows.

Console blocks: each ``$ `` line (``\\`` continues it) runs in bash, stdout and stderr together; the lines after
it, up to the next ``$ ``, are its output. Python blocks are doctests sharing one namespace. In shown output a line
``...`` stands for any lines and ``...`` within a line for any text; elapsed times (``in 1.9 s``) are not compared.
A block preceded by ``<!-- not run: why -->`` is not run.
"""

from __future__ import annotations

import doctest
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

README = Path(__file__).parents[1] / "README.md"
RUN = ("console", "python")
NOT_RUN = re.compile(r"<!--\s*not run:[^>]*-->")
ELAPSED = re.compile(r"\bin \d+(?:\.\d+)? s\b")


class ReadmeError(ValueError):
    """A block the test cannot read: a fence left open, text after a closing fence, a stray marker."""


@dataclass(frozen=True)
class Block:
    language: str
    text: str
    line: int  # the README line of its first content line
    run: bool


@dataclass
class Command:
    line: int
    shell: str
    shown: list[str] = field(default_factory=list)


def blocks(text: str) -> list[Block]:
    """The README's fenced blocks; ``run`` is False for those right after a not-run marker.

    Raises:
        ReadmeError: A fence left open, a closing fence with text after it, or a marker before no runnable block.
    """
    lines, found, opened = text.splitlines(), [], None
    for number, line in enumerate(lines, 1):
        if not line.startswith("```"):
            continue
        if opened is None:
            opened = number
            continue
        if line.rstrip() != "```":
            raise ReadmeError(f"README.md:{number}: text after a closing fence: {line!r}")
        before = next((s.strip() for s in reversed(lines[:opened - 1]) if s.strip()), "")
        found.append(Block(lines[opened - 1][3:].strip(), "\n".join(lines[opened:number - 1]) + "\n", opened + 1,
                           not NOT_RUN.fullmatch(before)))
        opened = None
    if opened is not None:
        raise ReadmeError(f"README.md:{opened}: a fence that is never closed")
    if sum(bool(NOT_RUN.fullmatch(s.strip())) for s in lines) != sum(not b.run and b.language in RUN for b in found):
        raise ReadmeError("README.md: a `<!-- not run: ... -->` marker that is not right before a console or "
                          "python block")
    return found


def commands(block: Block) -> list[Command]:
    """A console block's commands with the output shown after each."""
    found: list[Command] = []
    for offset, line in enumerate(block.text.splitlines()):
        if line.startswith("$ "):
            found.append(Command(block.line + offset, line[2:]))
        elif found and found[-1].shell.endswith("\\") and not found[-1].shown:
            found[-1].shell += "\n" + line
        elif found:
            found[-1].shown.append(line)
        elif line.strip():
            raise ReadmeError(f"README.md:{block.line + offset}: output before any `$ ` command")
    return found


def _normalised(lines: list[str]) -> list[str]:
    lines = [ELAPSED.sub("in <t> s", line.rstrip()) for line in lines]
    while lines and not lines[-1]:
        lines.pop()
    return lines


def matches(shown: list[str], printed: str) -> bool:
    """Whether printed output is what is shown (``...`` lines and ``...`` within a line match anything)."""
    pattern = "".join(r"(?:[^\n]*\n)*?" if line.strip() == "..." else
                      ".*?".join(map(re.escape, line.split("..."))) + r"\n" for line in _normalised(shown))
    return re.fullmatch(pattern, "".join(f"{line}\n" for line in _normalised(printed.splitlines()))) is not None


def _run_console(block: Block, cwd: Path, env: dict[str, str]) -> list[str]:
    failures = []
    for command in commands(block):
        done = subprocess.run(["bash", "-c", command.shell], cwd=cwd, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, timeout=300)
        if not matches(command.shown, done.stdout):
            failures.append(f"README.md:{command.line}: $ {command.shell}\n--- shown\n" + "\n".join(command.shown)
                            + f"\n--- printed (exit {done.returncode})\n{done.stdout}")
    return failures


def _run_python(block: Block, namespace: dict[str, object]) -> list[str]:
    test = doctest.DocTestParser().get_doctest(block.text, namespace, f"README.md:{block.line}", str(README),
                                               block.line - 1)
    report: list[str] = []
    doctest.DocTestRunner(optionflags=doctest.ELLIPSIS).run(test, out=report.append, clear_globs=False)
    namespace.update(test.globs)  # a DocTest runs in a copy: the next block sees this one's names
    return report


@pytest.mark.long
def test_the_readme_examples_run_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bin_dir = Path(sys.executable).parent
    assert shutil.which("tactile-data", path=str(bin_dir)), f"no tactile-data in {bin_dir}"
    tour = tmp_path / "tour"
    tour.mkdir()
    monkeypatch.chdir(tour)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONUNBUFFERED": "1"}
    namespace: dict[str, object] = {}
    failures = []
    for block in blocks(README.read_text(encoding="utf-8")):
        if block.run and block.language == "console":
            failures += _run_console(block, tour, env)
        elif block.run and block.language == "python":
            failures += _run_python(block, namespace)
    assert not failures, "\n\n".join(failures)


def test_a_wrong_output_or_a_broken_fence_is_caught() -> None:
    assert matches(["converted 4 in 2.7 s -> out", "..."], "converted 4 in 0.3 s -> out\nmore\nlines\n")
    assert matches(["a ... c"], "a b c\n")
    assert not matches(["converted 4 in 2.7 s -> out"], "converted 3 in 2.7 s -> out\n")
    assert not matches(["one"], "one\ntwo\n")
    with pytest.raises(ReadmeError, match="text after a closing fence"):
        blocks("```console\n$ true\n``` text\n")
    with pytest.raises(ReadmeError, match="marker"):
        blocks("<!-- not run: no reason -->\n\nprose\n```console\n$ true\n```\n")
    marked = blocks("<!-- not run: needs a camera -->\n```console\n$ record\n```\n```console\n$ true\n```\n")
    assert [b.run for b in marked] == [False, True]
