"""The examples run as a user runs them (small sizes): the experiment's tables and
figures, the sweep with its plot, and the simulated SpaceMouse driving `vfd` to the
end of the path (the daemon's own summary says so, with no simulator contact)."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("vfixtures", reason="the vfixtures wheel is not installed")
pytest.importorskip("matplotlib", reason="the examples plot with matplotlib")

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
PHANTOM = ROOT / "assets" / "scenes" / "nasal_phantom.toml"


def run(args, timeout, **kw):
    r = subprocess.run([sys.executable, *map(str, args)], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout, **kw)
    assert r.returncode == 0, f"{args[0]} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def test_experiment_figures_quick(tmp_path):
    out = tmp_path / "fig"
    run([EXAMPLES / "experiment_figures.py", "--quick", "--scene", PHANTOM, "--out", out,
         "--no-progress"], timeout=600)
    files = {p.name for p in out.rglob("*") if p.is_file()}
    for stem in ("fig5", "fig6", "fig7"):
        assert any(f.startswith(stem) and f.endswith(".png") for f in files), (stem, files)
    md = [p for p in out.rglob("*.md")]
    assert md, files
    text = "\n".join(p.read_text() for p in md)
    assert "Table I" in text and "Table II" in text
    assert "0.993" in text  # the paper's hands-on tracker error beside ours


def test_sweep_example_small(tmp_path):
    out = tmp_path / "sweep"
    run([EXAMPLES / "sweep_ray.py", "--engine", "local", "--workers", "2", "--scene", PHANTOM,
         "--subjects", "1", "--k-d", "0.2,0.5", "--margins-mm", "1", "--modes", "hands_on",
         "--time-limit", "3", "--out", out, "--no-progress"], timeout=600)
    files = {p.suffix for p in out.rglob("*") if p.is_file()}
    assert ".csv" in files and ".png" in files, files


def test_spacemouse_drives_vfd_to_the_end(tmp_path):
    env = os.environ.get("VFD_BIN")
    vfd = Path(env) if env else ROOT / "target" / "release" / "vfd"
    if not vfd.is_file():
        pytest.skip(f"no daemon binary at {vfd}")
    prefix = f"vf/pytest-mouse-{os.getpid()}/"
    log = open(tmp_path / "vfd.out", "wb")
    proc = subprocess.Popen([str(vfd), "run", "--mode", "teleop", "--no-record", "--prefix",
                             prefix, "--duration", "300"], cwd=ROOT, stdout=log,
                            stderr=subprocess.STDOUT)
    try:
        out = run([EXAMPLES / "spacemouse_teleop.py", "--prefix", prefix, "--attach-timeout",
                   "60", "--time-limit", "150"], timeout=240)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        log.close()
    summary = (tmp_path / "vfd.out").read_text(errors="replace")
    assert "reached the end" in summary and "did not reach" not in summary, summary[-2000:]
    m = re.search(r"simulator \(ground truth\): (\d+) contacts", summary)
    assert m and int(m.group(1)) == 0, summary[-2000:]
    assert out.strip(), "the example printed nothing"
