"""The README and docs/ stay true: the Python API example runs, the files they name exist, and the README's
test command is CI's."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = sorted((ROOT / "docs").glob("*.md"))

#: a path into the repository as the docs name it: from one of these folders, not inside another path
#: (``/var/log/offboard/``) nor a URL, ending in a file name or a folder
PATH = re.compile(r"(?<![\w./:<>-])((?:missions|offboard|plant_emulator|bench|tests|deploy|docs)/[\w./<>-]*[\w/>])")
#: links and images in markdown: ``](target)``, relative to the file they are in
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")


def named_paths(text: str) -> list[str]:
    """Repository paths a text names, less placeholders (``NAME.yaml``, ``<time>``) and globs."""
    out = []
    for rel in PATH.findall(text):
        rel = rel.rstrip(".")
        if "*" in rel or "<" in rel or re.search(r"(^|/)[A-Z][A-Z_]+(\.|/|$)", rel):
            continue
        out.append(rel)
    return out


def test_api_example_runs():
    code = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "api.md").read_text(), re.S).group(1)
    ns: dict = {}
    exec(compile(code, "docs/api.md", "exec"), ns)
    assert ns["sp"].is_finite()


@pytest.mark.parametrize("doc", [ROOT / "README.md", *DOCS], ids=lambda p: str(p.relative_to(ROOT)))
def test_named_files_exist(doc):
    text = doc.read_text()
    missing = [rel for rel in named_paths(text) if not (ROOT / rel).exists()]
    missing += [t for t in LINK.findall(text) if "://" not in t and not (doc.parent / t).exists()]
    assert not missing, f"{doc.relative_to(ROOT)} names files that do not exist: {missing}"


def test_named_paths_catches_a_missing_file():
    assert named_paths("see `offboard/no_such_module.py` and docs/nope.md.") == ["offboard/no_such_module.py",
                                                                                  "docs/nope.md"]
    assert named_paths("offboard/vehicles/NAME.yaml, tests/<time>-x/, missions/*.yaml, /var/log/offboard/") == []


def test_docs_index_lists_every_doc():
    index = (ROOT / "docs" / "README.md").read_text()
    for doc in DOCS:
        if doc.name != "README.md":
            assert f"]({doc.name})" in index, doc.name


def test_two_setup_commands_match_ci():
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = re.search(r"# 2\..*\n(.*)\n", README).group(1).strip()
    assert test_cmd in ci
