"""The repo is self-contained: no file cites a file outside it, and comments carry no issue
numbers (the design notes and protocol facts the code relies on are in docs/)."""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
SKIP = {".git", ".venv", "build", "runs", "__pycache__", ".pytest_cache"}
PATTERNS = [re.compile(p) for p in (r"\bDESIGN\.md", r"\bSTYLE\.md", r"\bshared/",
                                    r"\bENV_DOC_TABLES\b", r"\b[Ii]ssue \d+", r"thesis\.txt")]


def _files():
    for p in ROOT.rglob("*"):
        if p.is_file() and not (SKIP & set(p.relative_to(ROOT).parts)) and \
                not any(part.endswith(".egg-info") for part in p.parts) and \
                p.suffix in (".py", ".md", ".c", ".toml", ".cfg", ".txt", ".yaml", ".yml"):
            yield p


def _hits(text):
    return [m.group(0) for pat in PATTERNS for m in pat.finditer(text)]


def test_no_reference_to_files_outside_the_repo():
    bad = {}
    for p in _files():
        if p.name == "test_self_contained.py":
            continue
        hits = _hits(p.read_text(errors="replace"))
        if hits:
            bad[str(p.relative_to(ROOT))] = sorted(set(hits))
    assert not bad, bad


def test_the_scan_finds_a_reference():
    assert _hits("see DESIGN.md §3 (issue 12)") == ["DESIGN.md", "issue 12"]
    assert "docs/design.md" in (ROOT / "docs" / "design.md").as_posix()
