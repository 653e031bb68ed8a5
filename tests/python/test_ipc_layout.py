"""The ctypes declarations of docs/ipc.md lay every record out as the Rust side does.

Executes the document's declaration block (nothing else of this project) and compares
every struct's size, alignment, field names, offsets and sizes, and every payload's
type name, with the JSON that the Rust side prints (`vf_daemon::wire::layout`):

* `VF_PRINT_LAYOUT_BIN`: the built `print_layout` example, run as it is (scripts/check.sh
  passes the one `cargo test` built);
* else `cargo run --release -p vf-daemon --example print_layout` (skipped without cargo).

Needs only the standard library (ctypes), not the iceoryx2 package.
"""

import ctypes
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC_PATH = ROOT / "docs" / "ipc.md"
sys.path.insert(0, str(ROOT / "tests" / "python_ipc"))
from _docblocks import block  # noqa: E402

DECL: dict = {}
exec(compile(block("vf_ipc ctypes declarations"), str(DOC_PATH), "exec"), DECL)
DECLARED = {k: v for k, v in DECL.items()
            if isinstance(v, type) and issubclass(v, ctypes.Structure)}


SCALARS = {"u32": ctypes.c_uint32, "u64": ctypes.c_uint64, "i64": ctypes.c_int64,
           "f64": ctypes.c_double}


def ctype_of(rust: str):
    """The ctypes type that declares a field of the Rust type `rust`."""
    m = re.fullmatch(r"\[(\w+); (\d+)\]", rust)
    if m:
        return ctype_of(m.group(1)) * int(m.group(2))
    return SCALARS.get(rust) or DECLARED[rust]


def same_ctype(a, b) -> bool:
    if issubclass(a, ctypes.Array) and issubclass(b, ctypes.Array):
        return a._length_ == b._length_ and same_ctype(a._type_, b._type_)
    return a is b


@pytest.fixture(scope="module")
def rust_layout():
    exe = os.environ.get("VF_PRINT_LAYOUT_BIN")
    if exe:
        cmd = [exe]
    elif shutil.which("cargo"):
        cmd = ["cargo", "run", "--quiet", "--release", "-p", "vf-daemon", "--example",
               "print_layout"]
    else:
        pytest.skip("neither VF_PRINT_LAYOUT_BIN nor cargo: cannot print the Rust layout")
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True,
                         timeout=1800)
    return {t["name"]: t for t in json.loads(out.stdout)}


def test_every_rust_type_is_declared(rust_layout):
    assert sorted(rust_layout) == sorted(DECLARED)


@pytest.mark.parametrize("name", sorted(DECLARED))
def test_declaration_matches_rust(name, rust_layout):
    cls = DECLARED[name]
    t = rust_layout.get(name)
    assert t is not None, f"{name} is declared in docs/ipc.md but not a Rust wire type"
    assert ctypes.sizeof(cls) == t["size"], "size"
    assert ctypes.alignment(cls) == t["align"], "alignment"
    type_name = cls.type_name() if hasattr(cls, "type_name") else None
    assert type_name == t["type_name"], "type name"
    assert [f[0] for f in cls._fields_] == [f["name"] for f in t["fields"]], "fields"
    declared_types = dict(cls._fields_)
    for f in t["fields"]:
        d = getattr(cls, f["name"])
        assert (d.offset, d.size) == (f["offset"], f["size"]), f"{name}.{f['name']}"
        assert same_ctype(declared_types[f["name"]], ctype_of(f["type"])), (
            f"{name}.{f['name']}: declared {declared_types[f['name']]}, Rust {f['type']}")
