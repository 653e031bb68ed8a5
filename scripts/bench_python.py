#!/usr/bin/env python3
"""The cost of the Python layer of `vfixtures`, each figure against the Rust loop it
wraps, measured in one run (BENCHMARKS.md, "Python wheel").

1. `Controller.step` from Python: a hands-on pull along the bundled phantom's path,
   stepped from Python (`q += result.dq`, reading `result.dq`), against the same
   inputs replayed by a fresh controller in a Rust loop (`_bench_step_loop_s`): the
   median per step of each and the difference (the issue's limit: Rust + 5 µs).
2. Batched FK over 10,000 configurations: `Scene.fk(Q)` (input conversion, the loop,
   the (N, 4, 4) array) against the Rust loop over the same rows
   (`_bench_fk_loop_s`): medians over repeats and their ratio (limit: 2x).
3. The command-to-state round trip through a running `vfd` (teleoperation, 1 kHz):
   a Python `Client` against the Rust client (`examples/roundtrip`), alternated, same
   daemon, same protocol (send a zero deflection when a state arrives, wait for the
   first state whose accepted-command count includes it): medians and the difference
   (limit: Rust + 20 µs). Skipped when the binaries are missing.

Usage: scripts/bench_python.py [--samples N] [--rounds N] [--vfd PATH] [--roundtrip PATH]
(from the repository root, in the venv where the wheel is installed).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import vfixtures
from vfixtures import _native

ROOT = Path(__file__).resolve().parents[1]


def median_us(xs) -> float:
    return float(statistics.median(xs)) * 1e6


def bench_step(steps: int, rounds: int) -> dict:
    scene = vfixtures.Scene.load(ROOT / "assets/scenes/nasal_phantom.toml")
    q0 = scene.home_q.copy()
    # The pull: 2 N along the path tangent at the start, in the tool frame, fixed for
    # the run (the same inputs are replayed in Rust).
    t = scene.path.closest(scene.fk(q0)[:3, 3]).tangent
    force = scene.fk(q0)[:3, :3].T @ (2.0 * t)
    clock = time.perf_counter

    def python_pass():
        ctl = vfixtures.Controller(scene)
        q = q0.copy()
        qs = np.empty((steps, scene.dof))
        dt = np.empty(steps)
        for i in range(steps):
            qs[i] = q
            t0 = clock()
            r = ctl.step(q, force=force)
            dq = r.dq
            dt[i] = clock() - t0
            q = q + dq
        return qs, dt, r

    py, rust = [], []
    for _ in range(rounds):  # alternated: a drift of the machine hits both
        qs, dt, r = python_pass()
        py.append(float(median_us(dt)))
        rust.append(float(median_us(_native._bench_step_loop_s(scene, qs, np.tile(force, (steps, 1))))))
    return {"python_us": statistics.median(py), "rust_us": statistics.median(rust),
            "python_runs": py, "rust_runs": rust, "steps": steps,
            "progress": r.path_progress}


def bench_fk(n: int, repeats: int) -> dict:
    scene = vfixtures.Scene.load(ROOT / "assets/scenes/nasal_phantom.toml")
    rng = np.random.default_rng(1)
    lo, hi = scene.lower_limits, scene.upper_limits
    qs = lo + rng.random((n, scene.dof)) * (hi - lo)
    py = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = scene.fk(qs)
        py.append(time.perf_counter() - t0)
    assert out.shape == (n, 4, 4)
    rust = _native._bench_fk_loop_s(scene, qs, repeats)
    p, r = statistics.median(py), statistics.median(rust)
    return {"python_ms": p * 1e3, "rust_ms": r * 1e3, "ratio": p / r, "n": n}


def python_roundtrip(prefix: str, samples: int) -> float:
    c = vfixtures.Client(prefix, attach_timeout=30.0)
    c.set_mode("teleop")
    c.enable()
    rtt = []
    pending = None
    clock = time.perf_counter
    zero = np.zeros(3)
    deadline = time.monotonic() + 60 + samples / 500
    while len(rtt) < samples:
        if time.monotonic() > deadline:
            raise RuntimeError("timed out waiting for states")
        s = c.wait_state(0.5)
        accepted = s.commands_accepted
        if pending is not None:
            want, sent = pending
            if accepted < want:
                continue
            rtt.append(clock() - sent)
        sent = clock()
        c.servo_cv(zero)
        pending = (accepted + 1, sent)
    c.disable()
    c.close()
    return median_us(rtt)


def rust_roundtrip(exe: Path, prefix: str, samples: int) -> float:
    out = subprocess.run([str(exe), prefix, str(samples)], capture_output=True, text=True,
                         timeout=120 + samples / 100, check=True).stdout
    m = re.search(r"median ([\d.]+) µs", out)
    if not m:
        raise RuntimeError(f"no median in the roundtrip output: {out}")
    return float(m.group(1))


def bench_roundtrip(vfd: Path, roundtrip: Path, samples: int, rounds: int) -> dict | None:
    if not (vfd.is_file() and roundtrip.is_file()):
        print(f"round trip skipped: need {vfd} and {roundtrip} (cargo build --release "
              f"-p vf-daemon --bin vfd --example roundtrip)")
        return None
    prefix = f"vf/bench-py-{os.getpid()}/"
    proc = subprocess.Popen([str(vfd), "run", "--mode", "teleop", "--no-record", "--prefix",
                             prefix, "--duration", "900"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        vfixtures.Client(prefix, attach_timeout=60.0).close()
        rust, py = [], []
        for _ in range(rounds):  # alternated, so that drift of the machine hits both
            rust.append(rust_roundtrip(roundtrip, prefix, samples))
            time.sleep(0.3)  # the lease released by the Rust client's disable
            py.append(python_roundtrip(prefix, samples))
            time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
    return {"rust_us": statistics.median(rust), "python_us": statistics.median(py),
            "rust_runs": rust, "python_runs": py, "samples": samples}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--fk-n", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=3)
    tgt = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    ap.add_argument("--vfd", type=Path, default=tgt / "release" / "vfd")
    ap.add_argument("--roundtrip", type=Path, default=tgt / "release" / "examples" / "roundtrip")
    a = ap.parse_args()
    print(f"vfixtures {vfixtures.__version__}, Python {sys.version.split()[0]}, numpy {np.__version__}")
    s = bench_step(a.steps, a.rounds)
    print(f"Controller.step: Python {s['python_us']:.2f} µs, Rust {s['rust_us']:.2f} µs (medians "
          f"of {a.rounds} alternated runs of {s['steps']} steps: Python "
          f"{[round(x, 2) for x in s['python_runs']]}, Rust {[round(x, 2) for x in s['rust_runs']]}): "
          f"{s['python_us'] - s['rust_us']:+.2f} µs (limit +5)")
    f = bench_fk(a.fk_n, a.repeats)
    print(f"batched FK of {f['n']}: Python {f['python_ms']:.3f} ms, Rust loop {f['rust_ms']:.3f} ms "
          f"median over {a.repeats}: {f['ratio']:.2f}x (limit 2x)")
    r = bench_roundtrip(a.vfd, a.roundtrip, a.samples, a.rounds)
    if r:
        print(f"round trip through vfd: Python {r['python_us']:.1f} µs, Rust {r['rust_us']:.1f} µs "
              f"(medians of {a.rounds} alternated runs of {r['samples']}: Python "
              f"{[round(x, 1) for x in r['python_runs']]}, Rust {[round(x, 1) for x in r['rust_runs']]}): "
              f"{r['python_us'] - r['rust_us']:+.1f} µs (limit +20)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
