"""Checks the ctypes declarations of docs/ipc.md against the Rust layout.

Runs the declaration block of docs/ipc.md (nothing else of this project), then
compares every struct's size, alignment, field names, offsets and sizes, and every
payload's type name, with the JSON that the Rust side prints:

    cargo run --release -p vf-daemon --example print_layout > layout.json
    python3 tests/python_ipc/check_layout.py layout.json

Without an argument it runs the example itself (needs cargo). Exit status 0 when all
match. Needs only the standard library (ctypes); not the iceoryx2 package.
"""

import ctypes
import json
import pathlib
import subprocess
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _docblocks import block  # noqa: E402


def rust_layout(argv):
    if len(argv) > 1:
        return json.loads(pathlib.Path(argv[1]).read_text(encoding="utf-8"))
    root = pathlib.Path(__file__).resolve().parents[2]
    out = subprocess.run(
        ["cargo", "run", "--quiet", "--release", "-p", "vf-daemon", "--example", "print_layout"],
        cwd=root, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def main(argv):
    declared = {}
    exec(compile(block("vf_ipc ctypes declarations"), "docs/ipc.md", "exec"), declared)
    failures = []
    checked = 0
    for t in rust_layout(argv):
        cls = declared.get(t["name"])
        if cls is None:
            failures.append(f"{t['name']}: not declared in docs/ipc.md")
            continue
        if ctypes.sizeof(cls) != t["size"]:
            failures.append(f"{t['name']}: size {ctypes.sizeof(cls)} != {t['size']}")
        if ctypes.alignment(cls) != t["align"]:
            failures.append(f"{t['name']}: alignment {ctypes.alignment(cls)} != {t['align']}")
        name = cls.type_name() if hasattr(cls, "type_name") else None
        if name != t["type_name"]:
            failures.append(f"{t['name']}: type name {name!r} != {t['type_name']!r}")
        names = [f[0] for f in cls._fields_]
        if names != [f["name"] for f in t["fields"]]:
            failures.append(f"{t['name']}: fields {names} != {[f['name'] for f in t['fields']]}")
        for f in t["fields"]:
            d = getattr(cls, f["name"], None)
            if d is None:
                continue
            if (d.offset, d.size) != (f["offset"], f["size"]):
                failures.append(
                    f"{t['name']}.{f['name']}: offset/size {(d.offset, d.size)} != "
                    f"{(f['offset'], f['size'])}")
            checked += 1
    for f in failures:
        print("MISMATCH", f)
    print(f"{checked} fields checked, {len(failures)} mismatches")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
