"""Reads the Python code blocks of docs/ipc.md, so that the scripts here run exactly
what the document says."""

import pathlib
import re

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "ipc.md"


def block(marker: str) -> str:
    """The ```python block of docs/ipc.md whose first line is `# <marker>`."""
    text = DOC.read_text(encoding="utf-8")
    for code in re.findall(r"```python\n(.*?)```", text, re.S):
        if code.startswith(f"# {marker}"):
            return code
    raise LookupError(f"no python block starting with '# {marker}' in {DOC}")
