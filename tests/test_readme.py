"""The README stays true: its Python API example runs, and the commands and files it names exist."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_api_example_runs():
    code = re.search(r"## Python API.*?```python\n(.*?)```", README, re.S).group(1)
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["sp"].is_finite()


def test_named_files_exist():
    for rel in re.findall(r"`((?:missions|offboard|plant_emulator|bench|tests)/[\w./-]+\.(?:py|yaml))`", README):
        assert (ROOT / rel).exists(), rel


def test_two_setup_commands_match_ci():
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = re.search(r"# 2\..*\n(.*)\n", README).group(1).strip()
    assert test_cmd in ci
