"""Independent-oracle tests of the `vfixtures` wheel.

Every test computes the expected answer WITHOUT vfixtures (the oracle only reads what
vfixtures was asked about: the scene file, the URDF, the mesh files, or the inputs it
was given) and compares:

* kinematics   -> Pinocchio (FK, link poses, frame Jacobians) and finite differences;
* distances    -> coal (hpp-fcl) capsule-vs-BVH distances on the scene's meshes and on
                  the mesh files read by trimesh, and a brute-force numpy
                  segment-triangle distance;
* contact pairs-> the same brute force per tool sub-segment, with the documented
                  certified tolerance of the pair search;
* path         -> scipy.interpolate.make_interp_spline, scipy.integrate.quad,
                  scipy.optimize.minimize_scalar;
* registration -> numpy SVD (Kabsch/Arun) and scipy Rotation.align_vectors, the
                  Fitzpatrick-West-Maurer (1998) formulas re-implemented here, and a
                  seeded Monte-Carlo estimate.

Both the bundled scene (nasal_phantom) and TRIDENT are covered; TRIDENT's data lives
outside the project (../shared/data/trident) and its tests skip, with the reason
printed, when it is absent.

Run from the repository root:
    python -m pytest -q tests/python/test_vfixtures_oracles.py
"""

from __future__ import annotations

import math
from collections import Counter
import sys
try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

coal = pytest.importorskip("coal")
pin = pytest.importorskip("pinocchio")
trimesh = pytest.importorskip("trimesh")
from scipy import integrate, interpolate, optimize  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

import vfixtures as vf  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCENE_DIR = ROOT / "assets" / "scenes"
SCENE_NAMES = ["nasal_phantom", "trident"]

# Documented defaults of the pair search (docs: vf_core::geometry::pairs::
# PairSearchSettings, `tolerance_m` 1e-6 m and `relative_tolerance` 0.01), used when the
# scene file does not set `pairs.tolerance` / `pairs.relative_tolerance`.
DEFAULT_PAIR_TOLERANCE_M = 1e-6
DEFAULT_PAIR_RELATIVE_TOLERANCE = 0.01

UNIT_M = {"mm": 1e-3, "m": 1.0}


# --------------------------------------------------------------------------------------
# scene files, read without vfixtures
# --------------------------------------------------------------------------------------


def read_toml(name: str) -> dict:
    with open(SCENE_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def missing_data(name: str) -> str | None:
    """Why the scene cannot be loaded (a mesh file outside the project absent), or None."""
    doc = read_toml(name)
    for a in doc.get("anatomy", []):
        p = (SCENE_DIR / a["file"]).resolve()
        if not p.is_file():
            return f"scene {name}: data file {p} is absent (TRIDENT data is not part of the project)"
    return None


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return Rotation.from_euler("xyz", rpy).as_matrix()


def transform_entry(entry: dict | None, unit: float) -> np.ndarray:
    """A scene-file transform (rotation matrix or rpy_deg, translation in file unit)."""
    t = np.eye(4)
    if entry is None:
        return t
    if "rotation" in entry:
        t[:3, :3] = np.asarray(entry["rotation"], dtype=float)
    elif "rpy_deg" in entry:
        t[:3, :3] = rpy_matrix(np.radians(entry["rpy_deg"]))
    t[:3, 3] = np.asarray(entry.get("translation", [0.0, 0.0, 0.0]), dtype=float) * unit
    return t


def apply_h(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ t[:3, :3].T + t[:3, 3]


# --------------------------------------------------------------------------------------
# Kabsch / Arun (numpy SVD) and the Fitzpatrick-West-Maurer formulas
# --------------------------------------------------------------------------------------


def kabsch(p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """Rigid T (4x4) minimising sum |T from_i - to_i|^2, reflection guarded."""
    cf, ct = p_from.mean(0), p_to.mean(0)
    h = (p_from - cf).T @ (p_to - ct)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = ct - r @ cf
    return t


def kabsch_batch(p_from: np.ndarray, p_to: np.ndarray):
    """Batched Kabsch: (K, N, 3) each -> R (K, 3, 3), t (K, 3)."""
    cf, ct = p_from.mean(1, keepdims=True), p_to.mean(1, keepdims=True)
    h = np.einsum("kni,knj->kij", p_from - cf, p_to - ct)
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    ut = np.swapaxes(u, 1, 2)
    d = np.sign(np.linalg.det(v @ ut))
    dm = np.zeros_like(h)
    dm[:, 0, 0] = 1.0
    dm[:, 1, 1] = 1.0
    dm[:, 2, 2] = d
    r = v @ dm @ ut
    t = ct[:, 0, :] - np.einsum("kij,kj->ki", r, cf[:, 0, :])
    return r, t


def fwm_fre_rms(n: int, fle: float) -> float:
    """<FRE^2> = (1 - 2/N) <FLE^2> (Fitzpatrick, West & Maurer 1998, eq. 10)."""
    return math.sqrt(1.0 - 2.0 / n) * fle


def fwm_tre_rms(fiducials: np.ndarray, fle: float, targets: np.ndarray) -> np.ndarray:
    """<TRE^2(r)> = <FLE^2>/N (1 + 1/3 sum_k d_k^2 / f_k^2) (FWM 1998, eq. 46): d_k the
    target's distance from principal axis k of the fiducial configuration, f_k the RMS
    distance of the fiducials from that axis."""
    n = len(fiducials)
    c = fiducials.mean(0)
    x = fiducials - c
    _, axes = np.linalg.eigh(x.T @ x)
    xf = x @ axes
    xt = (np.atleast_2d(targets) - c) @ axes
    total_f = (xf**2).sum(1)
    total_t = (xt**2).sum(1)
    ratio = np.zeros(len(xt))
    for k in range(3):
        f2 = np.mean(total_f - xf[:, k] ** 2)
        d2 = total_t - xt[:, k] ** 2
        ratio += d2 / f2
    return np.sqrt(fle**2 / n * (1.0 + ratio / 3.0))


# --------------------------------------------------------------------------------------
# brute-force geometry (numpy, vectorised over triangles)
# --------------------------------------------------------------------------------------


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def closest_on_triangles(p, A, B, C):
    """Closest points of triangles ABC ((T, 3) each) to p ((3,) or (T, 3)); Ericson,
    Real-Time Collision Detection, 5.1.5 (Voronoi regions, vectorised)."""
    p = np.broadcast_to(p, A.shape)
    ab, ac = B - A, C - A
    ap, bp, cp = p - A, p - B, p - C
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        out = A + ab * (vb / den)[:, None] + ac * (vc / den)[:, None]  # interior
        # regions in reverse priority order: the last assignment wins
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out = np.where(m[:, None], B + (C - B) * w[:, None], out)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        w = d2 / (d2 - d6)
        out = np.where(m[:, None], A + ac * w[:, None], out)
        m = (d6 >= 0) & (d5 <= d6)
        out = np.where(m[:, None], C, out)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        v = d1 / (d1 - d3)
        out = np.where(m[:, None], A + ab * v[:, None], out)
        m = (d3 >= 0) & (d4 <= d3)
        out = np.where(m[:, None], B, out)
        m = (d1 <= 0) & (d2 <= 0)
        out = np.where(m[:, None], A, out)
    return out


def closest_segment_segments(p1, q1, P2, Q2):
    """Closest points between segment p1q1 and segments P2Q2 ((T, 3)); Ericson 5.1.9."""
    d1 = np.broadcast_to(q1 - p1, P2.shape)
    d2 = Q2 - P2
    r = p1 - P2
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    f = _dot(d2, r)
    c = _dot(d1, r)
    b = _dot(d1, d2)
    den = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 1e-30 * a * e, np.clip((b * f - c * e) / den, 0.0, 1.0), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
        t = np.clip(t, 0, 1)
    return p1 + d1 * s[:, None], P2 + d2 * t[:, None]


def point_segment_distance(x, a, b):
    ab = b - a
    t = np.clip(_dot(x - a, ab) / _dot(ab, ab), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[:, None] * ab), axis=1)


class BruteMesh:
    """A triangle mesh for brute-force segment distances."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        self.V = np.asarray(vertices, dtype=float)
        self.T = np.asarray(triangles, dtype=np.int64)
        self.A, self.B, self.C = self.V[self.T[:, 0]], self.V[self.T[:, 1]], self.V[self.T[:, 2]]
        self.cen = (self.A + self.B + self.C) / 3.0
        self.rad = np.sqrt(
            np.max([_dot(x - self.cen, x - self.cen) for x in (self.A, self.B, self.C)], axis=0)
        )

    def near(self, a, b, bound):
        """Indices of the triangles that may be within `bound` of segment ab (a
        bounding-sphere lower bound; every triangle within `bound` is included)."""
        return np.flatnonzero(point_segment_distance(self.cen, a, b) - self.rad <= bound)

    def segment_distance(self, a, b, subset=None):
        """Exact distance from segment ab to the mesh (or to the triangles `subset`):
        (distance, point on segment, point on mesh, triangle index); inf if empty."""
        idx = np.arange(len(self.T)) if subset is None else np.asarray(subset)
        if len(idx) == 0:
            return math.inf, None, None, -1
        # upper bound: the nearest vertex of the candidate triangles; then prune
        tv = np.unique(self.T[idx].ravel())
        ub = point_segment_distance(self.V[tv], a, b).min()
        idx = idx[point_segment_distance(self.cen[idx], a, b) - self.rad[idx] <= ub + 1e-9]
        A, B, C = self.A[idx], self.B[idx], self.C[idx]
        best_d = np.full(len(idx), np.inf)
        best_p = np.zeros((len(idx), 3))
        best_q = np.zeros((len(idx), 3))

        def update(P, Q):
            nonlocal best_d, best_p, best_q
            d = np.linalg.norm(P - Q, axis=1)
            m = d < best_d
            best_d = np.where(m, d, best_d)
            best_p = np.where(m[:, None], P, best_p)
            best_q = np.where(m[:, None], Q, best_q)

        for end in (a, b):
            update(np.broadcast_to(end, A.shape), closest_on_triangles(end, A, B, C))
        for P2, Q2 in ((A, B), (B, C), (C, A)):
            update(*closest_segment_segments(a, b, P2, Q2))
        # a segment crossing a triangle is at distance 0
        n = np.cross(B - A, C - A)
        sa, sb = _dot(n, a - A), _dot(n, b - A)
        cross = (sa * sb <= 0) & (sa != sb)
        if cross.any():
            ci = np.flatnonzero(cross)
            t = sa[ci] / (sa[ci] - sb[ci])
            X = a + t[:, None] * (b - a)
            inside = np.linalg.norm(closest_on_triangles(X, A[ci], B[ci], C[ci]) - X, axis=1) <= 1e-15
            best_d[ci[inside]] = 0.0
            best_p[ci[inside]] = X[inside]
            best_q[ci[inside]] = X[inside]
        k = int(np.argmin(best_d))
        return float(best_d[k]), best_p[k], best_q[k], int(idx[k])

    def point_to_triangle(self, p, tri):
        q = closest_on_triangles(p, self.A[[tri]], self.B[[tri]], self.C[[tri]])[0]
        return float(np.linalg.norm(q - p))


# --------------------------------------------------------------------------------------
# coal helpers
# --------------------------------------------------------------------------------------


def coal_bvh(vertices: np.ndarray, triangles: np.ndarray):
    m = coal.BVHModelOBBRSS()
    m.beginModel(len(triangles), len(vertices))
    m.addVertices(np.ascontiguousarray(vertices, dtype=float))
    m.addTriangles(np.ascontiguousarray(triangles, dtype=np.int64))
    m.endModel()
    return m


def coal_capsule_distance(a, b, radius, bvh) -> float:
    """coal's distance from the capsule (axis ab, radius) to the BVH model: the capsule
    is coal's Capsule(radius, length), local z axis, centred, placed at the segment."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, helper)
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    req = coal.DistanceRequest()
    # coal's default GJK tolerance (1e-6, relative) leaves errors up to ~1e-7 m on
    # these meshes; 1e-10 makes it agree with the brute force to ~1e-16 m
    req.gjk_tolerance = 1e-10
    res = coal.DistanceResult()
    return float(
        coal.distance(
            coal.Capsule(float(radius), length),
            coal.Transform3s(rot, 0.5 * (a + b)),
            bvh,
            coal.Transform3s(),
            req,
            res,
        )
    )


# --------------------------------------------------------------------------------------
# Pinocchio model of the scene's URDF (as scripts/fixtures/pinocchio_fixtures.py does)
# --------------------------------------------------------------------------------------


class PinRobot:
    """Pinocchio model of the URDF. The steady-hand URDF has no mimic joints and no
    joint off the base -> tool chain, so our q maps one-to-one onto Pinocchio joints by
    name (every joint has nq = nv = 1; none is continuous)."""

    def __init__(self, urdf: Path, base: str, tool: str, joint_names: list[str]):
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.base_fid = self.model.getFrameId(base, pin.BODY)
        self.tool_fid = self.model.getFrameId(tool, pin.BODY)
        self.idx_q, self.idx_v = [], []
        for name in joint_names:
            jid = self.model.getJointId(name)
            assert jid < self.model.njoints, f"Pinocchio has no joint {name}"
            j = self.model.joints[jid]
            assert j.nq == 1 and j.nv == 1, f"joint {name}: nq={j.nq}, nv={j.nv} (expected 1, 1)"
            self.idx_q.append(j.idx_q)
            self.idx_v.append(j.idx_v)
        assert self.model.nv == len(joint_names), "Pinocchio has joints our q does not drive"

    def q_pin(self, q):
        out = pin.neutral(self.model)
        out[self.idx_q] = q
        return out

    def frame_id(self, link: str) -> int:
        return self.model.getFrameId(link, pin.BODY)

    def has_link(self, link: str) -> bool:
        return self.model.existFrame(link, pin.BODY)

    def poses(self, q, links):
        """{link: 4x4 pose in the base frame}."""
        pin.framesForwardKinematics(self.model, self.data, self.q_pin(q))
        o_base = self.data.oMf[self.base_fid]
        return {lk: (o_base.inverse() * self.data.oMf[self.frame_id(lk)]).homogeneous for lk in links}

    def jacobian(self, q, link):
        """(6, dof) LOCAL_WORLD_ALIGNED frame Jacobian of `link` (linear rows: the
        frame origin's velocity), rotated into the base frame, and the frame pose."""
        qp = self.q_pin(q)
        j = pin.computeFrameJacobian(self.model, self.data, qp, self.frame_id(link), pin.LOCAL_WORLD_ALIGNED)
        pin.framesForwardKinematics(self.model, self.data, qp)
        o_base = self.data.oMf[self.base_fid]
        r_bt = o_base.rotation.T
        j = np.vstack([r_bt @ j[:3], r_bt @ j[3:]])[:, self.idx_v]
        pose = (o_base.inverse() * self.data.oMf[self.frame_id(link)]).homogeneous
        return j, pose


# --------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------


def scipy_path(scene, doc):
    """The scene path rebuilt by scipy: points_ct mapped by T_robot_ct, interpolated at
    the path's parameters (checked against chord length separately)."""
    path = scene.path
    pts = apply_h(np.asarray(scene.t_robot_ct), np.asarray(path.points_ct))
    spl = interpolate.make_interp_spline(np.asarray(path.sample_parameters), pts, k=5)
    return pts, spl


def ik_along_path(robot: PinRobot, spl, home_q, lower, upper, n=7):
    """Configurations with the tip on the scipy path: Newton on yaw, pitch and insertion
    (Pinocchio Jacobian), the stage (the RCM at the entry) and the roll held at home."""
    free = [3, 4, 5]
    q = np.array(home_q, dtype=float)
    out = []
    for u in np.linspace(0.0, 1.0, n):
        target = spl(u)
        ok = False
        for _ in range(50):
            j, pose = robot.jacobian(q, robot.model.frames[robot.tool_fid].name)
            err = target - pose[:3, 3]
            if np.linalg.norm(err) < 1e-12:
                ok = True
                break
            q[free] += np.linalg.solve(j[:3, free], err)
        if ok and np.all(q >= lower) and np.all(q <= upper):
            out.append(q.copy())
    return out


@pytest.fixture(scope="module", params=SCENE_NAMES)
def ctx(request):
    name = request.param
    reason = missing_data(name)
    if reason is not None:
        print(f"SKIP: {reason}", file=sys.stderr)
        pytest.skip(reason)
    try:
        scene = vf.Scene.load(SCENE_DIR / f"{name}.toml")
    except vf.MissingFileError as e:  # pragma: no cover - data vanished in between
        print(f"SKIP: {e}", file=sys.stderr)
        pytest.skip(str(e))
    doc = read_toml(name)
    unit = UNIT_M[doc.get("unit", "m")]
    urdf = (SCENE_DIR / doc["robot"]["urdf"]).resolve()
    robot = PinRobot(urdf, doc["robot"]["base_link"], doc["robot"]["tool_link"], scene.joint_names)
    lower, upper = np.asarray(scene.lower_limits), np.asarray(scene.upper_limits)
    pts, spl = scipy_path(scene, doc)
    path_q = ik_along_path(robot, spl, np.asarray(scene.home_q), lower, upper)
    assert len(path_q) >= 5, f"{name}: the oracle IK reached only {len(path_q)} of 7 path points"
    rng = np.random.default_rng(7)
    perturbed = []
    for _ in range(5):
        dq = rng.normal(0.0, 1.0, scene.dof) * np.array([1e-3, 1e-3, 1e-3, 0.02, 0.02, 2e-3, 0.2])
        perturbed.append(np.clip(np.asarray(scene.home_q) + dq, lower, upper))
    configs = [np.asarray(scene.home_q)] + path_q + perturbed
    print(f"{name}: {len(configs)} configurations (home, {len(path_q)} on the path by Pinocchio IK, {len(perturbed)} perturbed)")
    return SimpleNamespace(
        name=name,
        scene=scene,
        doc=doc,
        unit=unit,
        urdf=urdf,
        robot=robot,
        lower=lower,
        upper=upper,
        path_points=pts,
        spl=spl,
        configs=configs,
    )


@pytest.fixture(scope="module")
def geo(ctx):
    """The scene's meshes for the distance oracles: brute-force arrays, coal BVHs of
    `scene.mesh(i)`, and coal BVHs of the files as trimesh reads them (file unit,
    per-mesh transform and T_robot_ct applied here)."""
    scene, doc = ctx.scene, ctx.doc
    t_robot_ct = np.asarray(scene.t_robot_ct)
    meshes = []
    for i, entry in enumerate(doc["anatomy"]):
        v, t = scene.mesh(i)
        v, t = np.asarray(v), np.asarray(t, dtype=np.int64)
        path = (SCENE_DIR / entry["file"]).resolve()
        tm = trimesh.load_mesh(str(path), process=False)
        t_robot_file = t_robot_ct @ transform_entry(entry.get("transform"), ctx.unit)
        v_file = apply_h(t_robot_file, np.asarray(tm.vertices, dtype=float) * ctx.unit)
        f_file = np.asarray(tm.faces, dtype=np.int64)
        meshes.append(
            SimpleNamespace(
                name=entry["name"],
                file=path,
                margin=float(entry["margin"]) * ctx.unit,
                V=v,
                T=t,
                brute=BruteMesh(v, t),
                bvh=coal_bvh(v, t),
                V_file=v_file,
                T_file=f_file,
                bvh_file=coal_bvh(v_file, f_file),
            )
        )
    return meshes


# --------------------------------------------------------------------------------------
# 0. the robot model the scene reports, against the URDF XML and Pinocchio
# --------------------------------------------------------------------------------------


def test_robot_model_matches_urdf(ctx):
    scene, robot = ctx.scene, ctx.robot
    root = ET.parse(ctx.urdf).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    moving = [n for n, j in joints.items() if j.get("type") in ("revolute", "prismatic", "continuous")]
    assert scene.joint_names == moving, f"joint order {scene.joint_names} != URDF chain {moving}"
    for k, n in enumerate(scene.joint_names):
        lim = joints[n].find("limit")
        assert scene.joint_kinds[k] == joints[n].get("type"), f"{n}: kind {scene.joint_kinds[k]}"
        assert scene.lower_limits[k] == pytest.approx(float(lim.get("lower")), abs=1e-15), f"{n}: lower"
        assert scene.upper_limits[k] == pytest.approx(float(lim.get("upper")), abs=1e-15), f"{n}: upper"
        assert scene.velocity_limits[k] == pytest.approx(float(lim.get("velocity")), abs=1e-15), f"{n}: velocity"
        assert robot.model.lowerPositionLimit[robot.idx_q[k]] == pytest.approx(scene.lower_limits[k])
    assert scene.base_link == ctx.doc["robot"]["base_link"]
    assert scene.tool_link == ctx.doc["robot"]["tool_link"]
    np.testing.assert_allclose(scene.home_q, ctx.doc["robot"]["home_q"], atol=0, rtol=0, err_msg="home_q")
    links = [lk.get("name") for lk in root.findall("link")]
    assert sorted(scene.link_names) == sorted(links), f"posed links {scene.link_names} != URDF links {links}"


# --------------------------------------------------------------------------------------
# 1. forward kinematics against Pinocchio
# --------------------------------------------------------------------------------------


def random_configs(ctx, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(ctx.lower, ctx.upper, size=(n, ctx.scene.dof))


def test_fk_matches_pinocchio(ctx):
    scene, robot = ctx.scene, ctx.robot
    qs = random_configs(ctx, 200, 1998)
    links = [lk for lk in scene.link_names if robot.has_link(lk)]
    assert len(links) == len(scene.link_names), f"Pinocchio lacks some of {scene.link_names}"
    worst = 0.0
    for i, q in enumerate(qs):
        ref = robot.poses(q, links + [scene.tool_link])
        tool = np.asarray(scene.fk(q))
        err = np.abs(tool - ref[scene.tool_link]).max()
        worst = max(worst, err)
        assert err <= 1e-10, f"config {i} q={q}: tool pose differs from Pinocchio by {err:.3e}\n{tool}\n{ref[scene.tool_link]}"
        poses = np.asarray(scene.link_poses(q))
        assert poses.shape == (len(scene.link_names), 4, 4)
        for k, lk in enumerate(scene.link_names):
            err = np.abs(poses[k] - ref[lk]).max()
            assert err <= 1e-10, f"config {i}: link {lk} pose differs from Pinocchio by {err:.3e}"
        if i % 20 == 0:
            for lk in links:
                err = np.abs(np.asarray(scene.fk(q, link=lk)) - ref[lk]).max()
                assert err <= 1e-10, f"config {i}: fk(q, link={lk!r}) differs from Pinocchio by {err:.3e}"
    # the batched call is the per-config call, bit for bit
    batch = np.asarray(scene.fk(qs))
    single = np.stack([np.asarray(scene.fk(q)) for q in qs])
    assert batch.shape == (len(qs), 4, 4), f"batched fk shape {batch.shape}"
    assert np.array_equal(batch, single), f"batched fk differs from per-config fk by {np.abs(batch - single).max():.3e}"
    mid = "rcm_pitch_link"
    batch = np.asarray(scene.fk(qs, link=mid))
    single = np.stack([np.asarray(scene.fk(q, link=mid)) for q in qs])
    assert np.array_equal(batch, single), f"batched fk(link={mid}) differs from per-config by {np.abs(batch - single).max():.3e}"


# --------------------------------------------------------------------------------------
# 2. Jacobians against Pinocchio and finite differences
# --------------------------------------------------------------------------------------


def test_tip_jacobian_matches_pinocchio(ctx):
    scene, robot = ctx.scene, ctx.robot
    qs = random_configs(ctx, 200, 2005)
    for i, q in enumerate(qs):
        ref, _ = robot.jacobian(q, scene.tool_link)
        got = np.asarray(scene.tip_jacobian(q))
        assert got.shape == (6, scene.dof), f"tip_jacobian shape {got.shape}"
        err_lin = np.abs(got[:3] - ref[:3]).max()
        err_ang = np.abs(got[3:] - ref[3:]).max()
        assert err_lin <= 1e-9, f"config {i}: tip Jacobian linear rows differ from Pinocchio by {err_lin:.3e}\n{got[:3]}\n{ref[:3]}"
        assert err_ang <= 1e-9, f"config {i}: tip Jacobian angular rows differ from Pinocchio by {err_ang:.3e}\n{got[3:]}\n{ref[3:]}"
    batch = np.asarray(scene.tip_jacobian(qs))
    single = np.stack([np.asarray(scene.tip_jacobian(q)) for q in qs])
    assert batch.shape == (len(qs), 6, scene.dof)
    assert np.array_equal(batch, single), f"batched tip_jacobian differs by {np.abs(batch - single).max():.3e}"


def fd_point_jacobian(scene, q, p_link, link, h=1e-6):
    """Central differences of scene.fk(q, link) applied to a point fixed in the link."""
    cols = []
    ph = np.append(p_link, 1.0)
    for k in range(scene.dof):
        e = np.zeros(scene.dof)
        e[k] = h
        plus = np.asarray(scene.fk(q + e, link=link)) @ ph
        minus = np.asarray(scene.fk(q - e, link=link)) @ ph
        cols.append((plus[:3] - minus[:3]) / (2 * h))
    return np.column_stack(cols)


def test_point_jacobian_matches_pinocchio_and_finite_differences(ctx):
    scene, robot = ctx.scene, ctx.robot
    rng = np.random.default_rng(11)
    # margin so that q +- h stays inside the limits
    lo, hi = ctx.lower + 1e-5, ctx.upper - 1e-5
    qs = rng.uniform(lo, hi, size=(40, scene.dof))
    caps = np.asarray(scene.tool_capsules)
    tool_points = [caps[-1, 3:6], caps[0, 3:6], np.array([0.003, -0.002, 0.01])]
    other = [("pointer_shaft", np.array([0.0008, 0.0, 0.12])), ("rcm_pitch_link", np.array([0.01, 0.02, -0.03]))]
    cases = [(None, p) for p in tool_points] + other
    for i, q in enumerate(qs):
        for link, p in cases:
            name = scene.tool_link if link is None else link
            jl, pose = robot.jacobian(q, name)
            o = pose[:3, 3]
            p_robot = pose[:3, :3] @ p + o
            # v_p = v_o + w x (p - o)
            ref = jl[:3] + np.cross(jl[3:].T, p_robot - o).T
            got = np.asarray(scene.point_jacobian(q, p) if link is None else scene.point_jacobian(q, p, link=link))
            assert got.shape == (3, scene.dof)
            err = np.abs(got - ref).max()
            assert err <= 1e-9, f"config {i}, point {p} of {name}: point Jacobian differs from Pinocchio by {err:.3e}\n{got}\n{ref}"
            if i < 10:
                fd = fd_point_jacobian(scene, q, p, name)
                err = np.abs(got - fd).max()
                tol = 1e-8 + 1e-6 * np.abs(fd).max()
                assert err <= tol, f"config {i}, point {p} of {name}: point Jacobian differs from central differences of fk by {err:.3e} (tol {tol:.1e})"
    # batched
    p = tool_points[0]
    batch = np.asarray(scene.point_jacobian(qs, p))
    single = np.stack([np.asarray(scene.point_jacobian(q, p)) for q in qs])
    assert batch.shape == (len(qs), 3, scene.dof)
    assert np.array_equal(batch, single), f"batched point_jacobian differs by {np.abs(batch - single).max():.3e}"
    # the tool origin's point Jacobian is the tip Jacobian's linear block
    tip = np.asarray(scene.tip_jacobian(qs[0]))
    pj = np.asarray(scene.point_jacobian(qs[0], [0.0, 0.0, 0.0]))
    assert np.abs(tip[:3] - pj).max() <= 1e-15, "point_jacobian(q, 0) != tip_jacobian(q)[:3]"


# --------------------------------------------------------------------------------------
# 3. distances against coal and brute force
# --------------------------------------------------------------------------------------


def test_mesh_matches_file_read_by_trimesh(ctx, geo):
    """scene.mesh(i) is the file's surface (read by trimesh, unit converted, placed by the
    per-mesh transform and T_robot_ct) as sets of vertices and of triangles."""
    for i, m in enumerate(geo):
        tree = cKDTree(m.V)
        dist, nearest = tree.query(m.V_file)
        assert dist.max() <= 1e-12, f"mesh {m.name}: a file vertex is {dist.max():.3e} m from every scene vertex"
        dist_back, _ = cKDTree(m.V_file).query(m.V)
        assert dist_back.max() <= 1e-12, f"mesh {m.name}: a scene vertex is {dist_back.max():.3e} m from every file vertex"
        mapped = nearest[m.T_file]  # file triangles in scene vertex numbering

        def canon(t):  # rotation keeping the orientation, smallest index first
            r = np.argmin(t, axis=1)
            return np.stack([t[np.arange(len(t)), (r + k) % 3] for k in range(3)], axis=1)

        degenerate = (mapped[:, 0] == mapped[:, 1]) | (mapped[:, 1] == mapped[:, 2]) | (mapped[:, 0] == mapped[:, 2])
        area2 = np.linalg.norm(
            np.cross(m.V_file[m.T_file[:, 1]] - m.V_file[m.T_file[:, 0]], m.V_file[m.T_file[:, 2]] - m.V_file[m.T_file[:, 0]]),
            axis=1,
        )
        degenerate |= area2 == 0.0
        # multisets: a file may repeat a triangle (TRIDENT's bone_200k does), the scene keeps it
        file_set = Counter(map(tuple, canon(mapped[~degenerate]).tolist()))
        scene_set = Counter(map(tuple, canon(m.T).tolist()))
        assert scene_set == file_set, (
            f"mesh {m.name}: triangles differ from the file's: {sum((scene_set - file_set).values())} only in the scene, "
            f"{sum((file_set - scene_set).values())} only in the file ({degenerate.sum()} degenerate in the file)"
        )


def test_tool_distances_match_coal_and_brute_force(ctx, geo):
    scene = ctx.scene
    caps = np.asarray(scene.tool_capsules)
    worst = {"coal": 0.0, "coal_file": 0.0, "brute": 0.0}
    for ci_q, q in enumerate(ctx.configs):
        pose = np.asarray(ctx.robot.poses(q, [scene.tool_link])[scene.tool_link])  # Pinocchio pose
        d = scene.tool_distances(q)
        clear = np.asarray(d.clearance_m)
        axis = np.asarray(d.axis_distance_m)
        p_tool, p_surf, tri = np.asarray(d.p_tool), np.asarray(d.p_surface), np.asarray(d.triangle)
        assert clear.shape == (len(caps), len(geo)), f"clearance shape {clear.shape}"
        for c, cap in enumerate(caps):
            a, b, r = apply_h(pose, cap[:3]), apply_h(pose, cap[3:6]), cap[6]
            for k, m in enumerate(geo):
                where = f"{ctx.name} config {ci_q}, capsule {c}, mesh {m.name}"
                bd, _, _, _ = m.brute.segment_distance(a, b)
                err = abs(clear[c, k] - (bd - r))
                worst["brute"] = max(worst["brute"], err)
                assert err <= 1e-9, f"{where}: clearance {clear[c, k]:.12f} != brute-force {bd - r:.12f} (diff {err:.3e})"
                if bd > 0:
                    dc = coal_capsule_distance(a, b, r, m.bvh)
                    dcf = coal_capsule_distance(a, b, r, m.bvh_file)
                    for key, ref in (("coal", dc), ("coal_file", dcf)):
                        err = abs(clear[c, k] - ref)
                        worst[key] = max(worst[key], err)
                        assert err <= 1e-9, f"{where}: clearance {clear[c, k]:.12f} != {key} distance {ref:.12f} (diff {err:.3e})"
                assert abs(axis[c, k] - r - clear[c, k]) <= 1e-15, f"{where}: axis distance - radius != clearance"
                # the reported points realise the distance, on the axis and on the triangle
                assert abs(np.linalg.norm(p_tool[c, k] - p_surf[c, k]) - axis[c, k]) <= 1e-12, f"{where}: |p_tool - p_surface| != axis distance"
                assert point_segment_distance(p_tool[c, k][None], a, b)[0] <= 1e-12, f"{where}: p_tool is not on the capsule axis"
                dt = m.brute.point_to_triangle(p_surf[c, k], int(tri[c, k]))
                assert dt <= 1e-12, f"{where}: p_surface is {dt:.3e} m from its reported triangle {tri[c, k]}"
    print(f"{ctx.name}: worst |clearance - oracle|: " + ", ".join(f"{k} {v:.2e} m" for k, v in worst.items()))


def sub_segments(cap, sub_len):
    a, b = cap[:3], cap[3:6]
    n = max(1, math.ceil(np.linalg.norm(b - a) / sub_len))
    return [(a + (b - a) * k / n, a + (b - a) * (k + 1) / n) for k in range(n)]


def test_closest_pairs_match_brute_force(ctx, geo):
    """Every pair is the closest point pair of its sub-segment within the documented
    certified tolerance (`tol(d) = tolerance + relative_tolerance * max(0, d - radius -
    margin)`; reported d in [d_true, d_true + tol]); slack = clearance - margin - tol;
    every slot with clearance within margin + search distance is reported."""
    scene, doc = ctx.scene, ctx.doc
    pairs_doc = doc.get("pairs", {})
    sub_len = pairs_doc.get("sub_segment_length", 5e-3 / ctx.unit) * ctx.unit
    search = pairs_doc.get("search_distance", 3e-3 / ctx.unit) * ctx.unit
    max_pairs = pairs_doc.get("max_pairs", 32)
    tol_abs = pairs_doc.get("tolerance", DEFAULT_PAIR_TOLERANCE_M / ctx.unit) * ctx.unit
    tol_rel = pairs_doc.get("relative_tolerance", DEFAULT_PAIR_RELATIVE_TOLERANCE)
    caps = np.asarray(scene.tool_capsules)
    total_pairs = 0
    worst_excess = 0.0
    worst_coal = 0.0
    for ci_q, q in enumerate(ctx.configs):
        pose = np.asarray(ctx.robot.poses(q, [scene.tool_link])[scene.tool_link])
        global_clear = np.asarray(scene.tool_distances(q).clearance_m)
        cp = scene.closest_pairs(q)
        n = len(cp)
        total_pairs += n
        assert cp.active is None
        assert n <= max_pairs
        fields = dict(
            capsule=np.asarray(cp.capsule),
            sub=np.asarray(cp.sub_segment),
            mesh=np.asarray(cp.mesh),
            tri=np.asarray(cp.triangle),
            p_tool=np.asarray(cp.p_tool),
            p_tool_tool=np.asarray(cp.p_tool_tool),
            p_surf=np.asarray(cp.p_surface),
            normal=np.asarray(cp.normal),
            axis=np.asarray(cp.axis_distance_m),
            clear=np.asarray(cp.clearance_m),
            slack=np.asarray(cp.slack_m),
        )
        for key, v in fields.items():
            assert len(v) == n, f"Contacts.{key} has {len(v)} entries, {n} pairs"
        reported = {}
        for i in range(n):
            reported[(int(fields["capsule"][i]), int(fields["sub"][i]), int(fields["mesh"][i]))] = i
        assert len(reported) == n, f"config {ci_q}: a (capsule, sub-segment, mesh) slot is reported twice"
        # the oracle: every sub-segment against every mesh
        for c, cap in enumerate(caps):
            r = cap[6]
            a_all, b_all = apply_h(pose, cap[:3]), apply_h(pose, cap[3:6])
            subs = sub_segments(cap, sub_len)
            for k, m in enumerate(geo):
                r0 = r + m.margin + search  # report radius on the axis distance
                band = r0 + 1e-3
                cand = m.brute.near(a_all, b_all, band)
                for s, (sa, sb) in enumerate(subs):
                    a, b = apply_h(pose, sa), apply_h(pose, sb)
                    where = f"{ctx.name} config {ci_q}, capsule {c} sub-segment {s}/{len(subs)}, mesh {m.name}"
                    d_true, _, _, _ = m.brute.segment_distance(a, b, cand)
                    if d_true > band:
                        d_true = math.inf  # exact only within the band; beyond it: not reportable
                    elif d_true > 0:
                        dc = coal_capsule_distance(a, b, r, m.bvh) + r
                        worst_coal = max(worst_coal, abs(dc - d_true))
                        assert abs(dc - d_true) <= 1e-9, f"{where}: brute force {d_true:.12f} and coal {dc:.12f} disagree"
                    i = reported.get((c, s, k))
                    if i is None:
                        assert d_true > r0 or cp.dropped > 0, (
                            f"{where}: not reported although its axis distance {d_true:.9f} m is within "
                            f"radius + margin + search = {r0:.9f} m (dropped {cp.dropped})"
                        )
                        continue
                    d = fields["axis"][i]
                    tol = tol_abs + tol_rel * max(0.0, d - r - m.margin)
                    worst_excess = max(worst_excess, d - d_true)
                    assert d_true - 1e-12 <= d <= d_true + tol + 1e-12, (
                        f"{where}: reported axis distance {d:.12f} m outside [d_true, d_true + tol] = "
                        f"[{d_true:.12f}, {d_true + tol:.12f}]"
                    )
                    assert d_true <= r0 + tol + 1e-12, f"{where}: reported although d_true {d_true:.9f} > radius {r0 + tol:.9f}"
                    assert abs(fields["clear"][i] - (d - r)) <= 1e-15, f"{where}: clearance != axis distance - radius"
                    assert fields["clear"][i] >= global_clear[c, k] - 1e-12, (
                        f"{where}: pair clearance {fields['clear'][i]:.12f} below the capsule's exact clearance {global_clear[c, k]:.12f}"
                    )
                    slack = fields["clear"][i] - m.margin - tol
                    assert abs(fields["slack"][i] - slack) <= 1e-12, (
                        f"{where}: slack {fields['slack'][i]:.12e} != clearance - margin - tol(d) = {slack:.12e}"
                    )
                    pt, ps = fields["p_tool"][i], fields["p_surf"][i]
                    assert point_segment_distance(pt[None], a, b)[0] <= 1e-12, f"{where}: p_tool is not on its sub-segment"
                    assert np.abs(apply_h(pose, fields["p_tool_tool"][i]) - pt).max() <= 1e-12, f"{where}: p_tool_tool does not map to p_tool by the FK pose"
                    assert point_segment_distance(fields["p_tool_tool"][i][None], sa, sb)[0] <= 1e-12, f"{where}: p_tool_tool not on the tool-frame sub-segment"
                    assert abs(np.linalg.norm(pt - ps) - d) <= 1e-12, f"{where}: |p_tool - p_surface| != axis distance"
                    dt = m.brute.point_to_triangle(ps, int(fields["tri"][i]))
                    assert dt <= 1e-12, f"{where}: p_surface is {dt:.3e} m from its triangle {fields['tri'][i]}"
                    if d > 1e-9:
                        nrm = (pt - ps) / np.linalg.norm(pt - ps)
                        assert np.abs(fields["normal"][i] - nrm).max() <= 1e-9, f"{where}: normal {fields['normal'][i]} != (p_tool - p_surface)/|.| {nrm}"
                    del reported[(c, s, k)]
        assert not reported, f"config {ci_q}: pairs for slots that do not exist: {sorted(reported)}"
    print(f"{ctx.name}: {total_pairs} pairs over {len(ctx.configs)} configurations; "
          f"largest reported - exact axis distance {worst_excess:.3e} m; brute vs coal {worst_coal:.2e} m")
    if ctx.name == "nasal_phantom":
        assert total_pairs > 0, "no pairs at all: the pair test checked nothing"


# --------------------------------------------------------------------------------------
# 4. the path against scipy
# --------------------------------------------------------------------------------------


def chord_parameters(points):
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    u = np.concatenate([[0.0], np.cumsum(seg)])
    return u / u[-1]


def check_spline(path, spl, where, grid=np.linspace(0.0, 1.0, 2001)):
    """path.eval and derivatives 1-3 against the scipy BSpline on a dense grid."""
    np.testing.assert_allclose(path.knots, spl.t, rtol=0, atol=1e-14, err_msg=f"{where}: knots differ from scipy's")
    np.testing.assert_allclose(path.control_points, spl.c, rtol=0, atol=1e-12, err_msg=f"{where}: control points differ from scipy's")
    assert path.degree == 5
    for order in range(4):
        got = np.asarray(path.eval(grid, derivative=order))
        ref = spl(grid, nu=order)
        scale = max(1.0, np.abs(ref).max())
        err = np.abs(got - ref).max()
        assert err <= 1e-9 * scale, f"{where}: derivative {order} differs from scipy by {err:.3e} (scale {scale:.3g})"
        one = np.asarray(path.eval(0.37, derivative=order))
        assert one.shape == (3,) and np.abs(one - spl(0.37, nu=order)).max() <= 1e-9 * scale, f"{where}: scalar eval, derivative {order}"


def test_path_matches_scipy_spline(ctx):
    path, pts, spl = ctx.scene.path, ctx.path_points, ctx.spl
    doc_points = ctx.doc["path"].get("points")
    if doc_points is not None:
        np.testing.assert_allclose(path.points_ct, np.asarray(doc_points) * ctx.unit, atol=1e-15, err_msg="points_ct != the scene file's points")
    else:
        csv = np.loadtxt((SCENE_DIR / ctx.doc["path"]["file"]).resolve(), delimiter=",", skiprows=1)
        np.testing.assert_allclose(path.points_ct, csv * ctx.unit, atol=1e-15, err_msg="points_ct != the CSV's points")
    np.testing.assert_allclose(path.sample_parameters, chord_parameters(pts), atol=1e-14, err_msg="sample parameters are not the normalised chord lengths")
    np.testing.assert_allclose(path.eval(path.sample_parameters), pts, atol=1e-12, err_msg="the path does not interpolate its points")
    check_spline(path, spl, f"{ctx.name} path")


def test_path_arc_length_and_inverse(ctx):
    path, spl = ctx.scene.path, ctx.spl
    d1 = spl.derivative(1)

    def speed(u):
        return float(np.linalg.norm(d1(u)))

    breaks = np.unique(spl.t)

    def s_of(u):
        pts = breaks[(breaks > 0) & (breaks < u)]
        return integrate.quad(speed, 0.0, u, points=pts if len(pts) else None, epsabs=1e-14, epsrel=1e-13, limit=200)[0]

    total = s_of(1.0)
    assert abs(path.length_m - total) <= 1e-10, f"length_m {path.length_m:.12f} != quad {total:.12f}"
    us = np.concatenate([[0.0, 1.0], np.random.default_rng(3).uniform(0, 1, 25)])
    got = np.asarray(path.arc_length(us))
    ref = np.array([s_of(u) for u in us])
    err = np.abs(got - ref).max()
    assert err <= 1e-10, f"arc_length differs from quad by {err:.3e} m"
    assert float(path.arc_length(0.5)) == pytest.approx(s_of(0.5), abs=1e-10), "scalar arc_length"
    # parameter_at inverts arc_length, against a root of the quad arc length
    ss = np.linspace(0.0, total, 13)
    u_got = np.asarray(path.parameter_at(ss))
    for s, u in zip(ss, u_got):
        u_ref = 0.0 if s == 0 else (1.0 if s >= total else optimize.brentq(lambda x: s_of(x) - s, 0.0, 1.0, xtol=1e-15))
        assert abs(u - u_ref) <= 1e-9, f"parameter_at({s:.6f}) = {u:.12f}, quad inverse {u_ref:.12f}"
    back = np.asarray(path.parameter_at(got))
    assert np.abs(back - us).max() <= 1e-9, f"parameter_at(arc_length(u)) != u by {np.abs(back - us).max():.3e}"


def brute_closest(spl, x, n=20001):
    """Dense sampling, then minimize_scalar refinement around the best sample."""
    grid = np.linspace(0.0, 1.0, n)
    pts = spl(grid)
    d = np.linalg.norm(pts - x, axis=1)
    i = int(np.argmin(d))
    lo, hi = grid[max(i - 2, 0)], grid[min(i + 2, n - 1)]
    res = optimize.minimize_scalar(lambda u: float(np.linalg.norm(spl(u) - x)), bounds=(lo, hi), method="bounded", options={"xatol": 1e-13})
    u = res.x if res.fun < d[i] else grid[i]
    return float(u), float(np.linalg.norm(spl(u) - x))


def test_path_closest_matches_brute_force(ctx):
    path, spl = ctx.scene.path, ctx.spl
    rng = np.random.default_rng(17)
    u0 = rng.uniform(0.02, 0.98, 40)
    base = spl(u0)
    x = base + rng.normal(0.0, 2e-3, base.shape)  # within a few mm of the path
    # beyond both ends, along the end tangents
    t0, t1 = spl(0.0, nu=1), spl(1.0, nu=1)
    x = np.vstack([x, spl(0.0) - 0.004 * t0 / np.linalg.norm(t0), spl(1.0) + 0.004 * t1 / np.linalg.norm(t1)])
    proj = path.closest(x)
    u, pt, tan = np.asarray(proj.u), np.asarray(proj.point), np.asarray(proj.tangent)
    dist, arc, prog, at_end = np.asarray(proj.distance_m), np.asarray(proj.arc_length_m), np.asarray(proj.progress), np.asarray(proj.at_end)
    total = path.length_m
    for i, xi in enumerate(x):
        u_ref, d_ref = brute_closest(spl, xi)
        assert abs(dist[i] - d_ref) <= 1e-9, f"point {i}: distance {dist[i]:.12f} != brute-force {d_ref:.12f}"
        assert abs(u[i] - u_ref) <= 1e-6, f"point {i}: u {u[i]:.9f} != brute-force {u_ref:.9f}"
        assert np.abs(pt[i] - spl(u[i])).max() <= 1e-12, f"point {i}: point is not the curve at u"
        assert abs(np.linalg.norm(pt[i] - xi) - dist[i]) <= 1e-12, f"point {i}: distance != |point - x|"
        d1 = spl(u[i], nu=1)
        assert np.abs(tan[i] - d1 / np.linalg.norm(d1)).max() <= 1e-9, f"point {i}: tangent is not C'(u)/|C'(u)|"
        assert abs(prog[i] - arc[i] / total) <= 1e-12, f"point {i}: progress != arc length / length"
        assert abs(arc[i] - float(path.arc_length(u[i]))) <= 1e-12, f"point {i}: arc_length_m != arc_length(u)"
    assert u[-2] == 0.0 and not at_end[-2], f"a point before the start: u {u[-2]}, at_end {at_end[-2]}"
    assert u[-1] == 1.0 and at_end[-1], f"a point beyond the end: u {u[-1]}, at_end {at_end[-1]}"
    assert np.array_equal(at_end, u >= 1.0), f"at_end {at_end} is not (u == 1) for u {u}"
    single = path.closest(x[0])
    assert float(single.u) == u[0] and np.asarray(single.point).shape == (3,), "single-point closest differs from the batch"


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_path_interpolate_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    n = [6, 7, 11, 20][seed]
    # a random walk (no two points close), metres
    steps = rng.normal(0.0, 0.01, (n, 3)) + np.array([0.01, 0.0, 0.0])
    pts = np.cumsum(steps, axis=0) + rng.uniform(-0.05, 0.05, 3)
    path = vf.Path.interpolate(pts)
    u = chord_parameters(pts)
    spl = interpolate.make_interp_spline(u, pts, k=5)
    np.testing.assert_allclose(path.sample_parameters, u, atol=1e-14, err_msg="Path.interpolate: parameters are not the normalised chord lengths")
    check_spline(path, spl, f"Path.interpolate({n} random points)")
    assert np.asarray(path.points_ct).shape[0] == 0


# --------------------------------------------------------------------------------------
# 5. registration against Kabsch / FWM / Monte Carlo
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 4, 5, 8, 20])
def test_register_matches_kabsch(n):
    rng = np.random.default_rng(100 + n)
    for trial in range(5):
        p_from = rng.uniform(-0.05, 0.05, (n, 3))
        rot = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        trans = rng.uniform(-0.2, 0.2, 3)
        p_to = p_from @ rot.T + trans + rng.normal(0.0, 3e-4, (n, 3))
        reg = vf.register(p_from, p_to)
        ref = kabsch(p_from, p_to)
        # a second oracle for the rotation: scipy's Wahba solver on the centred sets
        r_sp, _ = Rotation.align_vectors(p_to - p_to.mean(0), p_from - p_from.mean(0))
        assert np.abs(ref[:3, :3] - r_sp.as_matrix()).max() <= 1e-9, "the two oracles disagree"
        t = np.asarray(reg.transform)
        err = np.abs(t - ref).max()
        assert err <= 1e-9, f"n={n} trial {trial}: transform differs from Kabsch by {err:.3e}\n{t}\n{ref}"
        assert abs(np.linalg.det(t[:3, :3]) - 1) <= 1e-12, "not a rotation"
        fre = np.linalg.norm(apply_h(ref, p_from) - p_to, axis=1)
        assert np.abs(np.asarray(reg.fre_m) - fre).max() <= 1e-12, f"n={n}: FRE per fiducial {reg.fre_m} != {fre}"
        assert abs(reg.fre_rms_m - math.sqrt(np.mean(fre**2))) <= 1e-12, "FRE RMS"
        targets = rng.uniform(-0.1, 0.1, (7, 3))
        assert np.abs(np.asarray(reg.apply(targets)) - apply_h(ref, targets)).max() <= 1e-9, "apply"
        assert np.abs(np.asarray(reg.apply(targets[0])) - apply_h(ref, targets[0])).max() <= 1e-9, "apply (one point)"
        truth = targets @ rot.T + trans
        tre = np.linalg.norm(apply_h(ref, targets) - truth, axis=1)
        assert np.abs(np.asarray(reg.tre(targets, truth)) - tre).max() <= 1e-9, "tre"


def test_register_reflection_guard():
    """A mirrored point set: the best proper rotation, not the reflection."""
    rng = np.random.default_rng(5)
    p_from = rng.uniform(-0.05, 0.05, (6, 3))
    p_to = p_from * np.array([1.0, 1.0, -1.0])
    t = np.asarray(vf.register(p_from, p_to).transform)
    assert np.linalg.det(t[:3, :3]) == pytest.approx(1.0, abs=1e-12), "registration returned a reflection"
    assert np.abs(t - kabsch(p_from, p_to)).max() <= 1e-9, "reflection-guarded transform differs from Kabsch"


def test_scene_registration_matches_kabsch(ctx):
    scene, doc = ctx.scene, ctx.doc
    reg_doc = doc["registration"]
    if "fiducials" in reg_doc:
        f = reg_doc["fiducials"]
        ct = np.asarray(f["ct"]) * ctx.unit
        rb = np.asarray(f["robot"]) * ctx.unit
        ref = kabsch(ct, rb)
        err = np.abs(np.asarray(scene.t_robot_ct) - ref).max()
        assert err <= 1e-12, f"T_robot_ct differs from Kabsch of the file's fiducials by {err:.3e}"
        np.testing.assert_allclose(scene.fiducials_ct, ct, atol=1e-15)
        fre = np.linalg.norm(apply_h(ref, ct) - rb, axis=1)
        assert np.abs(np.asarray(scene.registration.fre_m) - fre).max() <= 1e-12, "scene FRE per fiducial"
        assert scene.fle_rms_m == pytest.approx(f["fle_rms"] * ctx.unit, abs=1e-15)
    else:
        ref = transform_entry(reg_doc["transform"], ctx.unit)
        err = np.abs(np.asarray(scene.t_robot_ct) - ref).max()
        assert err <= 1e-9, f"T_robot_ct differs from the file's transform by {err:.3e}"
        assert scene.registration is None


@pytest.mark.parametrize("n", [3, 4, 6, 10])
def test_expected_fre_rms_matches_fwm_and_monte_carlo(n):
    fle = 3e-4
    got = vf.expected_fre_rms(n, fle)
    assert got == pytest.approx(fwm_fre_rms(n, fle), rel=1e-14, abs=1e-18), f"expected_fre_rms({n}) {got} != sqrt(1-2/N) FLE"
    rng = np.random.default_rng(40 + n)
    fid = rng.uniform(-0.04, 0.04, (n, 3))
    k = 20000
    noisy = fid + rng.normal(0.0, fle / math.sqrt(3.0), (k, n, 3))  # isotropic, RMS length fle
    r, t = kabsch_batch(np.broadcast_to(fid, noisy.shape), noisy)
    fre2 = np.sum((np.einsum("kij,nj->kni", r, fid) + t[:, None, :] - noisy) ** 2, axis=2)
    mc = math.sqrt(fre2.mean())
    assert abs(mc - got) <= 0.05 * got, f"N={n}: Monte-Carlo FRE RMS {mc:.4e} vs expected_fre_rms {got:.4e}"


def test_expected_tre_rms_matches_fwm_and_monte_carlo(ctx):
    scene = ctx.scene
    fid = np.asarray(scene.fiducials_ct)
    if len(fid) == 0:  # TRIDENT has no fiducials: use a synthetic set around the path
        rng = np.random.default_rng(9)
        fid = ctx.path_points.mean(0) + rng.uniform(-0.04, 0.04, (6, 3))
    fle = scene.fle_rms_m if scene.fle_rms_m is not None else 3e-4
    rng = np.random.default_rng(23)
    targets = np.vstack([ctx.path_points, fid.mean(0), fid.mean(0) + rng.uniform(-0.15, 0.15, (5, 3))])
    got = np.asarray(vf.expected_tre_rms(fid, fle, targets))
    ref = fwm_tre_rms(fid, fle, targets)
    assert got.shape == (len(targets),)
    err = np.abs(got - ref).max() / ref.min()
    assert err <= 1e-9, f"expected_tre_rms differs from the FWM formula by {err:.3e} (relative)\n{got}\n{ref}"
    k = 20000
    noisy = fid + rng.normal(0.0, fle / math.sqrt(3.0), (k, len(fid), 3))
    r, t = kabsch_batch(np.broadcast_to(fid, noisy.shape), noisy)
    moved = np.einsum("kij,nj->kni", r, targets) + t[:, None, :]
    mc = np.sqrt(np.mean(np.sum((moved - targets) ** 2, axis=2), axis=0))
    rel = np.abs(mc - got) / got
    assert rel.max() <= 0.05, f"Monte-Carlo TRE RMS differs from expected_tre_rms by {rel.max():.1%}\nMC  {mc}\ngot {got}"
