"""The Python API of the `vfixtures` wheel: behaviour, error classes and messages, the
typing stubs (mypy.stubtest) and the docstrings' examples (doctest).

Oracles: the simulated experiment against the `experiment` binary's trials.csv (the
same trials through the Rust CSV writer); the two QP backends against each other;
batched kinematics against per-configuration calls; the controller's motion against
the path (progress grows, the tip stays on it).
"""

import doctest
import importlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

vfixtures = pytest.importorskip(
    "vfixtures", reason="the vfixtures wheel is not installed (scripts/check.sh builds it)")

ROOT = Path(__file__).resolve().parents[2]
PHANTOM = ROOT / "assets" / "scenes" / "nasal_phantom.toml"


@pytest.fixture(scope="module")
def scene():
    return vfixtures.Scene.load(PHANTOM)


def tool_from_robot(scene, q, v_robot):
    """A robot-frame vector in the tool frame at q."""
    r = scene.fk(q)[:3, :3]
    return r.T @ np.asarray(v_robot)


# --- the scene and its queries -------------------------------------------------------


def test_scene_describes_the_bundled_phantom(scene):
    assert scene.name == "nasal_phantom"
    assert scene.dof == 7 and len(scene.joint_names) == 7
    assert scene.home_q.shape == (7,) and scene.home_q.dtype == np.float64
    assert np.all(scene.lower_limits <= scene.home_q) and np.all(scene.home_q <= scene.upper_limits)
    assert np.all(scene.velocity_limits > 0)
    assert scene.tool_link == "pointer_tip" and scene.base_link == "base"
    assert scene.tool_capsules.shape == (2, 7) and scene.tool_names == ["tip", "shaft"]
    np.testing.assert_allclose(scene.tool_capsules[:, 6], [0.001, 0.001])
    assert scene.mesh_names == ["cavity_wall"]
    np.testing.assert_allclose(scene.mesh_margins_m, [0.001])
    t = scene.t_robot_ct
    np.testing.assert_allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-12)
    assert scene.fiducials_ct.shape == (5, 3)
    reg = scene.registration
    assert reg is not None and reg.fre_m.shape == (5,)
    # The registration maps the CT fiducials onto the robot's measured ones: applying
    # the scene's transform to them reproduces the registration's FRE.
    f_robot = (t[:3, :3] @ scene.fiducials_ct.T).T + t[:3, 3]
    np.testing.assert_allclose(reg.apply(scene.fiducials_ct), f_robot, atol=1e-12)
    v, tri = scene.mesh(0)
    assert v.shape[1] == 3 and tri.shape[1] == 3 and tri.dtype == np.uint32
    assert tri.shape[0] == scene.triangle_count
    assert "k_d" in scene.controller_settings
    assert isinstance(scene.warnings, list)


def test_batched_kinematics_equal_single_calls(scene):
    rng = np.random.default_rng(7)
    lo, hi = scene.lower_limits, scene.upper_limits
    span = np.minimum(hi - lo, 0.2)
    qs = scene.home_q + (rng.random((50, scene.dof)) - 0.5) * span
    poses = scene.fk(qs)
    jac = scene.tip_jacobian(qs)
    pj = scene.point_jacobian(qs, [0.0, 0.0, -0.05])
    assert poses.shape == (50, 4, 4) and jac.shape == (50, 6, 7) and pj.shape == (50, 3, 7)
    for i in range(0, 50, 7):
        assert np.array_equal(poses[i], scene.fk(qs[i]))
        assert np.array_equal(jac[i], scene.tip_jacobian(qs[i]))
        assert np.array_equal(pj[i], scene.point_jacobian(qs[i], [0.0, 0.0, -0.05]))
    # A point at the tool origin moves as the tip Jacobian's linear rows say.
    np.testing.assert_allclose(scene.point_jacobian(qs[0], [0, 0, 0]), jac[0][:3], atol=1e-15)
    # Every link's pose; the tool link's is fk's.
    lp = scene.link_poses(qs[0])
    assert lp.shape == (len(scene.link_names), 4, 4)
    assert np.array_equal(lp[scene.link_names.index(scene.tool_link)], poses[0])
    assert np.array_equal(scene.fk(qs[0], link=scene.link_names[2]), lp[2])
    # Integer and list inputs are converted; the result is the same.
    assert np.array_equal(scene.fk(list(qs[0])), poses[0])
    assert np.array_equal(scene.fk(np.zeros(7, dtype=np.int32)), scene.fk(np.zeros(7)))


def test_pairs_and_distances_agree(scene):
    q = scene.home_q
    pairs = scene.closest_pairs(q)
    d = scene.tool_distances(q)
    assert len(pairs) >= 1 and pairs.active is None
    assert d.clearance_m.shape == (2, 1) and d.p_tool.shape == (2, 1, 3)
    # The pair search certifies each reported distance to tol(d) = 1e-6 + 0.01 x the
    # pair's slack beyond the margin (the scene's defaults): d_true <= d_rep <= d_true +
    # tol, and folds tol into the slack. The exact clearance of a capsule bounds its
    # pairs' from below.
    beyond = pairs.clearance_m - 0.001
    tol = 1e-6 + 0.01 * np.maximum(beyond, 0.0)
    np.testing.assert_allclose(pairs.slack_m, beyond - tol, atol=1e-15)
    for c in range(2):
        sel = pairs.capsule == c
        if sel.any():
            best = np.argmin(np.where(sel, pairs.clearance_m, np.inf))
            assert pairs.clearance_m[best] >= d.clearance_m[c, 0] - 1e-12
            assert pairs.clearance_m[best] <= d.clearance_m[c, 0] + tol[best] + 1e-12
    n = np.linalg.norm(pairs.normal, axis=1)
    np.testing.assert_allclose(n, 1.0, atol=1e-12)
    # The normal points from the surface to the tool axis point.
    gap = pairs.p_tool - pairs.p_surface
    np.testing.assert_allclose(np.linalg.norm(gap, axis=1), pairs.axis_distance_m, atol=1e-12)


def test_path_queries(scene):
    p = scene.path
    assert p.degree == 5 and p.length_m == pytest.approx(0.0604, abs=5e-4)
    u = np.linspace(0, 1, 11)
    pts = p.eval(u)
    assert pts.shape == (11, 3) and p.eval(0.5).shape == (3,)
    proj = p.closest(pts)
    np.testing.assert_allclose(proj.u, u, atol=1e-9)
    np.testing.assert_allclose(proj.distance_m, 0.0, atol=1e-9)
    s = p.arc_length(u)
    assert s[0] == 0.0 and s[-1] == pytest.approx(p.length_m, rel=1e-12)
    np.testing.assert_allclose(p.parameter_at(s), u, atol=1e-10)
    single = p.closest(pts[3] + [0.0, 0.0, 0.002])
    assert isinstance(single.u, float) and single.point.shape == (3,)
    assert single.distance_m == pytest.approx(0.002, rel=0.05)


def test_registration_recovers_a_known_transform():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 3)) * 0.05
    angle = 0.4
    r = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    b = a @ r.T + [0.01, -0.02, 0.03]
    reg = vfixtures.register(a, b)
    np.testing.assert_allclose(reg.transform[:3, :3], r, atol=1e-12)
    np.testing.assert_allclose(reg.transform[:3, 3], [0.01, -0.02, 0.03], atol=1e-12)
    assert reg.fre_rms_m < 1e-12
    np.testing.assert_allclose(reg.tre(a[:2], b[:2]), 0.0, atol=1e-12)
    assert vfixtures.expected_fre_rms(5, 0.001) == pytest.approx(np.sqrt(0.6) * 0.001)
    assert isinstance(vfixtures.expected_tre_rms(a, 0.001, a.mean(axis=0)), float)
    assert vfixtures.expected_tre_rms(a, 0.001, a[:3]).shape == (3,)


# --- the controller ------------------------------------------------------------------


def test_controller_moves_the_tip_along_the_path(scene):
    ctl = vfixtures.Controller(scene)
    assert (ctl.state, ctl.dof, ctl.backend) == ("ENABLED", 7, "dense")
    q = scene.home_q.copy()
    first = None
    for _ in range(3000):
        # A hands-on pull of 2 N along the path's tangent at the tip, in the tool frame.
        tip = scene.fk(q)[:3, 3]
        t = scene.path.closest(tip).tangent
        r = ctl.step(q, force=tool_from_robot(scene, q, 2.0 * t))
        assert r.state == "ENABLED" and r.hold_reason is None, r
        first = first if first is not None else r.path_progress
        q = q + r.dq
    assert r.path_progress > first + 0.05, (first, r.path_progress)
    assert r.tip_error_m < 2e-4
    c = r.constraints
    assert c.active is not None and c.active.shape == (len(c),)
    assert r.dq.shape == (7,) and r.dp_desired.shape == (3,)
    assert r.solver == "dense" and r.solver_status == "solved"
    assert r.iterations >= 1 and r.step_time_s > 0 and r.solve_time_s > 0
    assert r.min_slack_after_m >= -2e-6
    # Holds and their reasons.
    held = ctl.step(q)
    assert (held.hold_reason, held.solver_status, held.solver) == ("no_input", "not_run", None)
    ctl.disable()
    h = ctl.step(q, force=[0, 0, 1.0])
    assert (h.state, h.hold_reason, h.limiter) == ("DISABLED", "disabled", "hold")
    assert np.all(h.dq == 0)
    ctl.enable()
    big = ctl.step(q, force=[0, 0, 1e3])
    assert big.hold_reason == "input_out_of_range" and big.limiter_info["magnitude"] == 1e3


def test_backends_agree(scene):
    dense = vfixtures.Controller(scene, backend="dense", fallback=False)
    clar = vfixtures.Controller(scene, backend="clarabel", fallback=False)
    q = scene.home_q
    for f in ([0, 0, 1.0], [0.5, 0.2, 1.0], [1.0, -1.0, 0.5]):
        a, b = dense.step(q, force=f), clar.step(q, force=f)
        assert (a.solver, b.solver) == ("dense", "clarabel")
        np.testing.assert_allclose(a.dq, b.dq, atol=1e-7)
    teleop = dense.step(q, deflection=[0.0, 0.0, 0.5])
    assert teleop.hold_reason is None and np.linalg.norm(teleop.dq) > 0


# --- errors ----------------------------------------------------------------------------


def test_wrong_shapes_name_the_argument(scene):
    with pytest.raises(vfixtures.ShapeError, match=r"q: expected joint values of shape \(7,\) or \(N, 7\), got \(3,\)"):
        scene.fk([0.0, 0.0, 0.0])
    with pytest.raises(vfixtures.ShapeError, match=r"got \(2, 3, 7\)"):
        scene.tip_jacobian(np.zeros((2, 3, 7)))
    with pytest.raises(vfixtures.ShapeError, match=r"dtype"):
        scene.fk(np.array(["a"] * 7))
    with pytest.raises(ValueError):  # a ShapeError is a ValueError
        scene.closest_pairs(np.zeros(8))
    ctl = vfixtures.Controller(scene)
    with pytest.raises(vfixtures.ShapeError, match=r"force: expected points of shape \(3,\)"):
        ctl.step(scene.home_q, force=[1.0, 2.0])
    with pytest.raises(vfixtures.RangeError, match="not both"):
        ctl.step(scene.home_q, force=[0, 0, 1.0], deflection=[0, 0, 1.0])
    with pytest.raises(vfixtures.RangeError, match=r"u = 1.5"):
        scene.path.eval(1.5)
    with pytest.raises(vfixtures.RangeError, match="no_such_link"):
        scene.fk(scene.home_q, link="no_such_link")


def test_non_finite_values_name_the_entry(scene):
    q = scene.home_q.copy()
    q[3] = np.nan
    with pytest.raises(vfixtures.NonFiniteError, match=r"q\[3\] is NaN"):
        scene.fk(q)
    qs = np.tile(scene.home_q, (6, 1))
    qs[4, 2] = np.inf
    with pytest.raises(vfixtures.NonFiniteError, match=r"q\[4, 2\] is inf"):
        scene.fk(qs)
    with pytest.raises(vfixtures.NonFiniteError, match=r"force\[1\]"):
        vfixtures.Controller(scene).step(scene.home_q, force=[0.0, np.nan, 1.0])
    with pytest.raises(vfixtures.NonFiniteError):
        vfixtures.register(np.full((4, 3), np.nan), np.zeros((4, 3)))


def test_missing_files_raise_missing_file_error(tmp_path):
    with pytest.raises(vfixtures.MissingFileError) as e:
        vfixtures.Scene.load(tmp_path / "nope.toml")
    assert isinstance(e.value, FileNotFoundError)
    assert e.value.filename == str(tmp_path / "nope.toml")
    assert "nope.toml" in str(e.value)
    # A scene whose mesh file is missing names the mesh file.
    text = PHANTOM.read_text().replace("../anatomy/nasal_phantom.stl", "../anatomy/missing.stl")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('"../', f'"{ROOT}/assets/'))
    with pytest.raises(vfixtures.MissingFileError, match="missing.stl") as e:
        vfixtures.Scene.load(bad)
    assert e.value.filename.endswith("missing.stl")
    with pytest.raises(vfixtures.MissingFileError):
        vfixtures.Recording(tmp_path / "none.mcap")
    with pytest.raises(vfixtures.MissingFileError):
        vfixtures.run_experiment(tmp_path / "none.toml", subjects=1, trials=1)


def test_bad_files_and_settings_raise_specific_errors(tmp_path, scene):
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    with pytest.raises(vfixtures.SceneError, match="broken.toml"):
        vfixtures.Scene.load(broken)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(vfixtures.RecordingError, match="junk.mcap"):
        vfixtures.Recording(junk)
    with pytest.raises(vfixtures.SettingError, match=r"unknown name \"kd\".*k_d"):
        vfixtures.run_experiment(PHANTOM, subjects=1, trials=1, settings={"kd": 0.1})
    with pytest.raises(vfixtures.SettingError, match="k_d"):
        vfixtures.run_experiment(PHANTOM, subjects=1, trials=1, settings={"k_d": 3.0})
    with pytest.raises(vfixtures.SettingError, match="margin_m"):
        vfixtures.run_experiment(PHANTOM, subjects=1, trials=1, settings={"margin_m": -1.0})
    with pytest.raises(vfixtures.SettingError, match="control_rate_hz.*divide"):
        vfixtures.run_trial(PHANTOM, settings={"rate_hz": 300.0})
    with pytest.raises(vfixtures.SettingError, match="backend"):
        vfixtures.Controller(scene, backend="osqp")
    with pytest.raises(vfixtures.RegistrationError, match="at least 3"):
        vfixtures.register(np.zeros((2, 3)), np.zeros((2, 3)))
    assert "k" in vfixtures.setting_names() and "tool_stiffness_n_per_m" in vfixtures.setting_names()


def test_no_daemon_raises_daemon_not_running():
    prefix = f"vf/pytest-none-{os.getpid()}/"
    assert vfixtures.daemon_status(prefix) == "not_running"
    with pytest.raises(vfixtures.DaemonNotRunning, match=prefix) as e:
        vfixtures.Client(prefix)
    assert isinstance(e.value, ConnectionError)
    with pytest.raises(vfixtures.SettingError, match="prefix"):
        vfixtures.Client("no slash")


def test_every_error_is_a_vf_error():
    names = [n for n in vfixtures.errors.__all__ if n != "VfError"]
    for n in names:
        assert issubclass(getattr(vfixtures, n), vfixtures.VfError), n


# --- the simulated experiment ---------------------------------------------------------


def experiment_binary() -> Path:
    env = os.environ.get("VF_EXPERIMENT_BIN")
    return Path(env) if env else ROOT / "target" / "release" / "experiment"


def test_experiment_matches_the_experiment_binary(tmp_path):
    """The same trials through the Rust CSV writer and through the bindings: equal, bit
    for bit (the CSV numbers are shortest round-trip)."""
    exe = experiment_binary()
    if not exe.is_file():
        pytest.skip(f"no experiment binary at {exe} (cargo build --release -p vf-sim --bin experiment, or set VF_EXPERIMENT_BIN)")
    out = tmp_path / "report"
    subprocess.run([str(exe), "--scene", str(PHANTOM), "--subjects", "2", "--trials", "1",
                    "--workers", "2", "--out", str(out)], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL, timeout=600)
    csv = pd.read_csv(out / "trials.csv", keep_default_na=False, na_values=[""])
    e = vfixtures.run_experiment(PHANTOM, subjects=2, trials=1, workers=2)
    df = e.trials
    assert list(df.columns) == list(vfixtures.TRIALS_COLUMNS) == list(csv.columns)
    assert len(df) == len(csv) == 6
    for col in df.columns:
        a, b = df[col], csv[col]
        if a.dtype.kind == "f":
            assert np.array_equal(a.to_numpy(), b.to_numpy(dtype=float), equal_nan=True), col
        elif col == "end_reason":
            blank = lambda x: ["" if v is None or (isinstance(v, float) and np.isnan(v)) else v
                               for v in x.tolist()]
            assert blank(a) == blank(b), col
        else:
            assert a.astype(str).tolist() == b.astype(str).tolist(), col
    # Profiles: one row per sample of each trial, tagged with its trial.
    assert len(e.profiles) == int(df.profile_samples.sum())
    assert set(e.profiles["mode"]) == {"hands_on", "teleop", "freehand"}
    assert e.scenes.loc[0, "name"] == "nasal_phantom"
    assert e.paper["hands_on"]["error_tracker_mm"] == (0.993, 0.136)
    # One trial alone is the same trial.
    t = vfixtures.run_trial(PHANTOM, "teleop", subject=1, trial=0, subjects=2, trials=1)
    row = df[(df["mode"] == "teleop") & (df.subject == 1)].iloc[0]
    assert t.summary["avg_error_tracker_mm"] == row.avg_error_tracker_mm
    assert t.summary["seed"] == row.seed
    assert len(t.profile) == row.profile_samples


def test_the_paper_rate_runs_the_controller_at_100_hz():
    """`rate_hz` sets the controller's rate (the physics stays at 1 kHz): 100 control
    periods, and as many 10 ms samples, per simulated second."""
    t = vfixtures.run_trial(PHANTOM, "teleop", subject=3, settings={"rate_hz": 100.0, "time_limit_s": 1.0})
    assert t.summary["end"] == "timed_out"
    assert len(t.profile) == 100
    np.testing.assert_allclose(np.diff(t.profile.time_s), 0.01, atol=1e-12)


def test_long_work_releases_the_gil():
    """A trial runs on Rust threads without the GIL: a Python thread keeps running."""
    ticks = 0
    stop = threading.Event()

    def count():
        nonlocal ticks
        while not stop.is_set():
            ticks += 1
            time.sleep(0.001)

    th = threading.Thread(target=count)
    th.start()
    t0 = time.monotonic()
    vfixtures.run_trial(PHANTOM, "hands_on", subject=5, settings={"time_limit_s": 2.0})
    took = time.monotonic() - t0
    stop.set()
    th.join()
    # With the GIL held for the whole call the counter would stay near 0.
    assert ticks > 0.3 * took / 0.001 * 0.2, (ticks, took)


# --- the typing stubs and the docstrings ------------------------------------------------


def test_stubs_match_the_module():
    pytest.importorskip("mypy", reason="needs mypy (requirements-dev.txt)")
    r = subprocess.run([sys.executable, "-m", "mypy.stubtest", "vfixtures"],
                       capture_output=True, text=True, cwd=ROOT / "tests", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("module", ["vfixtures", "vfixtures.errors", "vfixtures.sim",
                                    "vfixtures.sweep", "vfixtures.recording"])
def test_docstring_examples(module, monkeypatch):
    monkeypatch.setenv("VF_ASSETS", str(ROOT / "assets"))
    m = importlib.import_module(module)
    result = doctest.testmod(m, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{module}: {result.failed} of {result.attempted} examples failed"
