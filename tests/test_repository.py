"""The repository keeps its promises: README commands, CI, documented modules."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)\n```", readme, re.S)
    assert len(blocks) >= 2
    test_command = blocks[1].strip()
    assert "pytest" in test_command
    assert test_command in (ROOT / ".ci" / "run").read_text()


def test_every_module_opens_with_a_docstring():
    for path in list((ROOT / "airship_fc").rglob("*.py")) + list((ROOT / "sitl").rglob("*.py")):
        text = path.read_text().lstrip()
        assert text.startswith('"""'), path
