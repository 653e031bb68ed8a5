"""Runs the Python client example of docs/ipc.md against a running daemon.

    cargo run --release -p vf-daemon --example ipc_daemon_stub &   # serves vf/stub/
    python3 tests/python_ipc/client_demo.py                          # VF_PREFIX to change

Needs the official binding: pip install iceoryx2==0.10.0. Executes the declaration
block and the client block of docs/ipc.md, nothing else.
"""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _docblocks import block  # noqa: E402

scope = {}
exec(compile(block("vf_ipc ctypes declarations"), "docs/ipc.md", "exec"), scope)
exec(compile(block("vf_ipc client example"), "docs/ipc.md", "exec"), scope)
