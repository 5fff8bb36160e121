"""A scripted walk through the commands of README.md and docs/*.md, taken from the documents
themselves: every line of a fenced ```bash block, every ``blindgrasp ...`` / ``python ...``
line of another fenced block, and every inline ```blindgrasp ...``` / ```python ...``` span.

Each runs in-process (``blindgrasp_gym.cli.main``; ``python train.py ARGS`` is ``main(["train",
*ARGS])``) in one temporary folder, in the documents' order, so that ``evaluate --agent
sb3:runs/train`` finds the model the ``train`` before it wrote. The ```python blocks run with
``exec``. A command is shortened only through its own flags: ``--episodes``,
``--max-episodes``, ``--total-timesteps``, ``--horizon-s`` and ``horizon_s`` in
``--env-kwargs`` are lowered (or added), and ``reproduce envelope``'s grid flags (``--masses``,
``--translations``, ``--rotations``) keep one value each. Commands that parse to the same
arguments run once.

Skipped, each with its reason in the ``-ra`` summary: ``sudo`` and ``ip link`` (machine
set-up), a real CAN bus (``socketcan``, ``can0``, or ``hardware run``/``check`` without
``--interface virtual``), ``pip install`` / virtual environments / ``setup.py`` (installation),
the test suite itself, the benchmarks (minutes each at their documented sizes), placeholders
(``DIR``, ``STUDY``, ``...``) and ``reproduce --all``, whose resets alone take ~25 s however short
the episodes (``tests/test_reproduce.py`` runs the studies).
"""

from __future__ import annotations

import importlib.util
import json
import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from blindgrasp_gym.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHORT = {"--episodes": 1, "--max-episodes": 1, "--total-timesteps": 64, "--horizon-s": 0.05}
HORIZON_S = 0.1             # horizon_s in --env-kwargs (a train's PPO rollout is 2048 steps)
ENVELOPE_GRID = {"--masses": "0.05", "--translations": "0.1", "--rotations": "0.1"}


@dataclass
class DocCommand:
    where: str                  # FILE:LINE
    text: str                   # as written
    argv: list[str] | None      # for main(), None for a python block or a skip
    skip: str | None = None     # why it does not run
    code: str | None = None     # a ```python block


def _fenced(text: str):
    """(language, first line number, body) of every fenced block."""
    for m in re.finditer(r"^[ \t]*```(\w*)\n(.*?)^[ \t]*```", text, re.S | re.M):
        yield m.group(1), text.count("\n", 0, m.start()) + 2, m.group(2)


def _raw_commands():
    """(where, command text) in document order; (where, None, code) for python blocks."""
    for doc in DOCS:
        text = doc.read_text()
        name = doc.relative_to(ROOT).as_posix()
        found = []
        for lang, line0, body in _fenced(text):
            if lang == "python":
                found.append((line0, None, body))
                continue
            joined = re.sub(r"\\\n\s*", " ", body)
            # line numbers: count the physical lines consumed by each logical line
            physical = line0
            for logical, raw in zip(joined.splitlines(), _logical_spans(body)):
                cmd = logical.strip()
                comment = re.match(r"#.*?((?:blindgrasp|python3?) .*)$", cmd)
                if comment:                     # a command quoted in a comment
                    cmd = comment.group(1)
                elif cmd.startswith("#"):
                    cmd = ""
                if cmd and (lang == "bash" or re.match(r"(blindgrasp|python3?) ", cmd)):
                    found.append((physical, cmd, None))
                physical += raw
        masked = re.sub(r"^[ \t]*```.*?^[ \t]*```", lambda m: "\n" * m.group(0).count("\n"),
                        text, flags=re.S | re.M)
        for m in re.finditer(r"`((?:blindgrasp|python3?) [^`]+)`", masked):
            found.append((masked.count("\n", 0, m.start()) + 1, " ".join(m.group(1).split()),
                          None))
        for line, cmd, code in sorted(found, key=lambda f: f[0]):
            yield f"{name}:{line}", cmd, code


def _logical_spans(body: str):
    """How many physical lines each logical line (backslash continuations joined) spans."""
    n = 1
    for line in body.splitlines():
        if line.rstrip().endswith("\\"):
            n += 1
            continue
        yield n
        n = 1


def _skip_reason(tokens: list[str]) -> str | None:
    head = " ".join(tokens[:3])
    if not tokens:
        return "empty"
    if tokens[0] == "sudo":
        return "sudo: sets up the machine's CAN interface"
    if tokens[0] in ("pip", "pip3") or head.startswith("python -m pip"):
        return "pip install: installs packages"
    if tokens[:3] in (["python3", "-m", "venv"], ["python", "-m", "venv"]) or tokens[0] in (
            ".", "source"):
        return "creates or activates a virtual environment"
    if tokens[:3] == ["python", "-m", "pytest"]:
        return "the test suite itself"
    if tokens[:2] == ["python", "setup.py"]:
        return "builds the C extensions (pip install does it)"
    if tokens[:2] == ["python", "benchmarks/reproductions_table.py"]:
        return "tabulates the output of reproduce --all (skipped, below)"
    if tokens[0] in ("python", "python3") and len(tokens) > 1 and \
            tokens[1].startswith("benchmarks/"):
        return f"benchmark {tokens[1]}: minutes at its documented size, timings not a walk"
    if tokens[:3] == ["blindgrasp", "hardware", "sim-device"]:
        return "a server that runs until stopped (tests/test_hardware_process.py runs it)"
    if any(t in ("socketcan", "can0") for t in tokens):
        return "needs a real CAN bus (socketcan / can0)"
    if tokens[:3] in (["blindgrasp", "hardware", "run"], ["blindgrasp", "hardware", "check"]) \
            and "virtual" not in tokens:
        return "needs a real CAN bus (the default --interface socketcan --channel can0)"
    if any(t in ("...", "STUDY") or t.endswith("DIR") for t in tokens):
        return "a placeholder (DIR / STUDY / ...), not a command"
    if "--ray" in tokens and importlib.util.find_spec("ray") is None:
        return 'Ray is not installed: pip install -e ".[distributed]" (CI installs it)'
    if tokens[:2] == ["blindgrasp", "reproduce"] and "--all" in tokens:
        return ("reproduce --all: its resets alone take ~25 s however short the episodes "
                "(tests/test_reproduce.py runs the studies)")
    return None


def _argv(tokens: list[str]) -> list[str]:
    if tokens[0] == "blindgrasp":
        return tokens[1:]
    if tokens[0] in ("python", "python3") and tokens[1] == "train.py":
        return ["train", *tokens[2:]]
    raise ValueError(f"not a blindgrasp command: {tokens}")


def _subparser(command: str):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices.get(command)


def _set(argv: list[str], flag: str, value, lower: bool = True) -> list[str]:
    """``argv`` with ``flag``'s value lowered to ``value`` (added if absent)."""
    if flag in argv:
        k = argv.index(flag) + 1
        if not lower or float(argv[k]) > float(value):
            argv[k] = str(value)
        return argv
    return [*argv, flag, str(value)]


def shorten(argv: list[str]) -> list[str]:
    """The command made short through its own flags."""
    if not argv or argv[0].startswith("-"):
        return argv
    sub = _subparser(argv[0])
    if sub is None:
        return argv
    own = sub._option_string_actions
    argv = list(argv)
    envelope = argv[:2] == ["reproduce", "envelope"]     # not a study: no --max-episodes
    for flag, value in SHORT.items():
        if flag in own and not (envelope and flag == "--max-episodes"):
            argv = _set(argv, flag, value)
    if "--env-kwargs" in own:
        kw = json.loads(argv[argv.index("--env-kwargs") + 1]) if "--env-kwargs" in argv else {}
        kw["horizon_s"] = min(float(kw.get("horizon_s", HORIZON_S)), HORIZON_S)
        argv = _set(argv, "--env-kwargs", json.dumps(kw), lower=False)
    if envelope:
        for flag, value in ENVELOPE_GRID.items():
            argv = _set(argv, flag, value, lower=False)
    return argv


def _expand_alternatives(tokens: list[str]) -> list[list[str]]:
    """``blindgrasp reproduce a | b | c`` (a choice written inline): one command per choice."""
    if "|" not in tokens:
        return [tokens]
    first = tokens.index("|") - 1
    alts = tokens[first::2]
    return [tokens[:first] + [a] for a in alts]


def doc_commands() -> list[DocCommand]:
    out, seen = [], set()
    parser = build_parser()
    for where, text, code in _raw_commands():
        if code is not None:
            out.append(DocCommand(where, "```python block", None, code=code))
            continue
        for part in (p.strip() for p in text.split("&&")):
            tokens = shlex.split(part, comments=True)
            for toks in _expand_alternatives(tokens):
                why = _skip_reason(toks)
                if why:
                    out.append(DocCommand(where, " ".join(toks), None, skip=why))
                    continue
                argv = shorten(_argv(toks))
                key = (repr(argv) if {"-h", "--help"} & set(argv) else
                       repr(sorted(vars(parser.parse_args(argv)).items(), key=str)))
                if key in seen:
                    continue
                seen.add(key)
                out.append(DocCommand(where, " ".join(toks), argv))
    return out


COMMANDS = doc_commands()


@pytest.fixture(scope="module")
def walk_dir(tmp_path_factory):
    """One folder for the whole walk, with the repository's configs/ (the docs name them)."""
    d = tmp_path_factory.mktemp("docs-walk")
    shutil.copytree(ROOT / "configs", d / "configs")
    return d


def test_the_docs_have_commands():
    ran = [c for c in COMMANDS if c.skip is None]
    assert len(ran) >= 15, [c.text for c in ran]
    texts = " ".join(c.text for c in ran)
    for needed in ("blindgrasp robustness", "blindgrasp evaluate", "python train.py",
                   "sb3:runs/train", "reproduce envelope", "blindgrasp info"):
        assert needed in texts, needed
    assert any(c.code for c in COMMANDS)


def test_shorten_uses_only_the_commands_own_flags():
    assert shorten(["robustness", "--hand", "Allegro"]) == [
        "robustness", "--hand", "Allegro", "--episodes", "1", "--horizon-s", "0.05"]
    argv = shorten(["train", "--total-timesteps", "4000", "--env-kwargs", '{"horizon_s": 3}'])
    assert argv[:3] == ["train", "--total-timesteps", "64"]
    assert json.loads(argv[argv.index("--env-kwargs") + 1]) == {"horizon_s": HORIZON_S}
    assert shorten(["list"]) == ["list"]
    assert shorten(["evaluate", "--episodes", "3"])[:3] == ["evaluate", "--episodes", "1"]


@pytest.mark.parametrize("cmd", COMMANDS, ids=[f"{c.where} {c.text[:70]}" for c in COMMANDS])
def test_doc_command(cmd, walk_dir, monkeypatch, capsys):
    if cmd.skip:
        pytest.skip(f"{cmd.text[:80]}: {cmd.skip}")
    monkeypatch.chdir(walk_dir)
    if cmd.code is not None:
        exec(compile(cmd.code, cmd.where, "exec"), {"__name__": "__docs__"})
        return
    assert cmd.argv is not None
    try:
        rc = main(cmd.argv)
    except SystemExit as exc:               # --help
        rc = exc.code or 0
    out = capsys.readouterr()
    assert rc == 0, f"{cmd.where}: blindgrasp {shlex.join(cmd.argv)}\n{out.err[-2000:]}"
