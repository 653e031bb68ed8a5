//! Prints the byte layout of every wire struct as JSON (type names, versions, sizes,
//! alignments, field offsets): what `tests/python/test_ipc_layout.py` compares its
//! ctypes declarations with.
//!
//! `cargo run --release -p vf-daemon --example print_layout`

fn main() {
    print!("{}", vf_daemon::wire::layout::wire_layouts_json());
}
