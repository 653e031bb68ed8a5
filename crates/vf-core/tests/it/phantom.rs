//! The bundled nasal-cavity phantom (`assets/anatomy/nasal_phantom*`): regenerated
//! byte for byte from `vf_testkit::phantom` (the generator that the `make_phantom` example runs), and checked against the requirements in
//! `docs/phantom.md` with a test-local brute force (every triangle for every query).
//!
//! Units: millimetres, phantom ("ct") frame: origin at the nostril aperture centre,
//! +x posterior, +y patient's left, +z up.

use vf_testkit::phantom as phantom_gen;

use nalgebra::{Matrix3, Point3, Vector3};
use std::path::PathBuf;

/// Tool (bent pointer): tip segment length, shaft length (mm), bend (deg), radius (mm).
const TIP_LEN_MM: f64 = 15.0;
const SHAFT_LEN_MM: f64 = 150.0;
const BEND_DEG: f64 = 20.0;
const TOOL_RADIUS_MM: f64 = 1.0;
/// Safety margin required by the virtual fixture, and the design slack on top (mm).
const SAFETY_MARGIN_MM: f64 = 1.0;
const SLACK_MM: f64 = 0.5;
/// Required clearance of every tool axis point (and of the path) from the surface.
const REQUIRED_CLEARANCE_MM: f64 = TOOL_RADIUS_MM + SAFETY_MARGIN_MM + SLACK_MM;
/// Axis sampling step (mm).
const STEP_MM: f64 = 0.1;

fn asset(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/anatomy")
        .join(name)
}

fn read_asset(name: &str) -> Vec<u8> {
    let path = asset(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// One mesh triangle with its stored normal and a bounding sphere for pruning.
struct Tri {
    v: [Point3<f64>; 3],
    n_stored: Vector3<f64>,
    centre: Point3<f64>,
    radius: f64,
}

/// Parses a binary STL (test-local: 80-byte header, u32 count, 50-byte records).
fn load_stl(bytes: &[u8]) -> Vec<Tri> {
    assert!(bytes.len() >= 84, "STL shorter than its header");
    let count = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
    assert_eq!(
        bytes.len(),
        84 + 50 * count,
        "STL size does not match its count"
    );
    let f = |off: usize| {
        f64::from(f32::from_le_bytes(
            bytes[off..off + 4].try_into().expect("4"),
        ))
    };
    (0..count)
        .map(|i| {
            let r = 84 + 50 * i;
            let vec = |o: usize| Vector3::new(f(r + o), f(r + o + 4), f(r + o + 8));
            let v = [12, 24, 36].map(|o| Point3::from(vec(o)));
            let centre = Point3::from((v[0].coords + v[1].coords + v[2].coords) / 3.0);
            let radius = v.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
            Tri {
                v,
                n_stored: vec(0),
                centre,
                radius,
            }
        })
        .collect()
}

/// Closest point on a triangle (Voronoi-region walk, derived from the barycentric
/// conditions; independent of any library).
fn closest_on_triangle(p: &Point3<f64>, [a, b, c]: &[Point3<f64>; 3]) -> Point3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Brute-force distance from `p` to the mesh and the index of the closest triangle.
/// Every triangle is visited; the bounding sphere only skips the exact computation
/// when it cannot beat the best so far.
fn distance_to_mesh(tris: &[Tri], p: &Point3<f64>) -> (f64, usize) {
    let (mut best, mut best_i) = (f64::INFINITY, usize::MAX);
    for (i, t) in tris.iter().enumerate() {
        if (p - t.centre).norm() - t.radius >= best {
            continue;
        }
        let d = (p - closest_on_triangle(p, &t.v)).norm();
        if d < best {
            (best, best_i) = (d, i);
        }
    }
    (best, best_i)
}

fn winding_normal(t: &Tri) -> Vector3<f64> {
    (t.v[1] - t.v[0]).cross(&(t.v[2] - t.v[0]))
}

fn parse_csv(text: &str, header: &str, skip_cols: usize) -> Vec<(String, Point3<f64>)> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(header), "CSV header");
    lines
        .map(|l| {
            let cols: Vec<&str> = l.split(',').collect();
            assert_eq!(cols.len(), skip_cols + 3, "CSV record `{l}`");
            let v: Vec<f64> = cols[skip_cols..]
                .iter()
                .map(|c| {
                    c.parse()
                        .unwrap_or_else(|e| panic!("bad number in `{l}`: {e}"))
                })
                .collect();
            (cols[..skip_cols].join(","), Point3::new(v[0], v[1], v[2]))
        })
        .collect()
}

fn mesh() -> Vec<Tri> {
    load_stl(&read_asset("nasal_phantom.stl"))
}

fn path_points() -> Vec<Point3<f64>> {
    let text = String::from_utf8(read_asset("nasal_phantom_path.csv")).expect("utf-8");
    parse_csv(&text, "x_mm,y_mm,z_mm", 0)
        .into_iter()
        .map(|(_, p)| p)
        .collect()
}

/// The path densified as a polyline, `STEP_MM` apart at most.
fn dense_path(path: &[Point3<f64>]) -> Vec<Point3<f64>> {
    let mut out = vec![path[0]];
    for w in path.windows(2) {
        let n = ((w[1] - w[0]).norm() / STEP_MM).ceil() as usize;
        out.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * (k as f64 / n as f64)));
    }
    out
}

#[test]
fn regenerated_files_are_byte_identical_to_the_committed_assets() {
    let files = phantom_gen::generate();
    let hint = "regenerate: cargo run --release -p vf-core --example make_phantom";
    assert!(
        files.stl == read_asset("nasal_phantom.stl"),
        "STL differs; {hint}"
    );
    assert!(
        files.path_csv.as_bytes() == read_asset("nasal_phantom_path.csv").as_slice(),
        "path CSV differs; {hint}"
    );
    assert!(
        files.fiducials_csv.as_bytes() == read_asset("nasal_phantom_fiducials.csv").as_slice(),
        "fiducials CSV differs; {hint}"
    );
    // Generation is a pure function: a second run gives the same bytes.
    assert!(phantom_gen::generate().stl == files.stl);
}

#[test]
fn mesh_is_an_oriented_tube_open_only_at_the_nostril_with_normals_into_the_cavity() {
    let bytes = read_asset("nasal_phantom.stl");
    assert!(bytes.len() < 1_000_000, "STL is {} bytes", bytes.len());
    let tris = load_stl(&bytes);
    assert!(
        (15_000..=20_000).contains(&tris.len()),
        "{} triangles",
        tris.len()
    );

    // Weld vertices by exact coordinates and count directed edges.
    let key = |p: &Point3<f64>| [p.x, p.y, p.z].map(f64::to_bits);
    let mut ids = std::collections::HashMap::new();
    let mut edges = std::collections::HashMap::new();
    for t in &tris {
        let n = winding_normal(t);
        assert!(n.norm() > 1e-3, "degenerate triangle");
        // Stored normal agrees with the winding.
        assert!(
            (n.normalize() - t.n_stored).norm() < 1e-5,
            "stored normal vs winding"
        );
        let idx = t.v.map(|p| {
            let next = ids.len();
            *ids.entry(key(&p)).or_insert(next)
        });
        for k in 0..3 {
            *edges.entry((idx[k], idx[(k + 1) % 3])).or_insert(0usize) += 1;
        }
    }
    // Consistent winding: no directed edge twice; an edge without its reverse is a
    // boundary edge, and the only boundary is the nostril rim in the plane x = 0.
    assert!(
        edges.values().all(|&c| c == 1),
        "a directed edge is used twice"
    );
    let mut pos = vec![Point3::origin(); ids.len()];
    for t in &tris {
        for p in t.v {
            pos[ids[&key(&p)]] = p;
        }
    }
    let boundary: Vec<(usize, usize)> = edges
        .keys()
        .filter(|(a, b)| !edges.contains_key(&(*b, *a)))
        .copied()
        .collect();
    assert!(boundary.len() >= 50, "{} boundary edges", boundary.len());
    for (a, b) in &boundary {
        assert!(
            pos[*a].x.abs() < 1e-6 && pos[*b].x.abs() < 1e-6,
            "boundary off x = 0"
        );
    }
    // Aperture: ellipse about 10 mm wide and 16 mm tall, centred at the origin.
    let ext = |f: fn(&Point3<f64>) -> f64| {
        let v = boundary.iter().map(|(a, _)| f(&pos[*a]));
        (
            v.clone().fold(f64::INFINITY, f64::min),
            v.fold(f64::NEG_INFINITY, f64::max),
        )
    };
    let (y0, y1) = ext(|p| p.y);
    let (z0, z1) = ext(|p| p.z);
    assert!(
        (9.5..=10.5).contains(&(y1 - y0)) && (y0 + y1).abs() < 0.2,
        "aperture y {y0}..{y1}"
    );
    assert!(
        (15.5..=16.5).contains(&(z1 - z0)) && (z0 + z1).abs() < 0.2,
        "aperture z {z0}..{z1}"
    );

    // Divergence theorem with the aperture closed by a fan in x = 0 (which adds no
    // volume about the origin): inward normals give a negative signed volume.
    let signed_volume: f64 = tris
        .iter()
        .map(|t| t.v[0].coords.dot(&t.v[1].coords.cross(&t.v[2].coords)) / 6.0)
        .sum();
    assert!(
        signed_volume < -5_000.0,
        "signed volume {signed_volume} mm^3"
    );

    // Posterior wall (face of the sphenoid) between 80 and 85 mm.
    let x_max = pos.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
    assert!(
        (80.0..=85.0).contains(&x_max),
        "posterior wall at x = {x_max}"
    );
}

/// Distance along the ray `p + t dir` (`dir` a unit vector) to its first mesh
/// crossing, by testing every triangle (Moeller-Trumbore).
fn ray_hit(tris: &[Tri], p: &Point3<f64>, dir: Vector3<f64>) -> Option<f64> {
    tris.iter()
        .filter_map(|t| {
            let (e1, e2) = (t.v[1] - t.v[0], t.v[2] - t.v[0]);
            let h = dir.cross(&e2);
            let det = e1.dot(&h);
            if det.abs() < 1e-12 {
                return None;
            }
            let s = p - t.v[0];
            let u = s.dot(&h) / det;
            let q = s.cross(&e1);
            let v = dir.dot(&q) / det;
            let d = e2.dot(&q) / det;
            (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && d > 0.0).then_some(d)
        })
        .reduce(f64::min)
}

fn height_above_floor(tris: &[Tri], p: &Point3<f64>) -> Option<f64> {
    ray_hit(tris, p, -Vector3::z())
}

#[test]
fn cavity_has_the_specified_size_floor_and_roof() {
    let tris = mesh();
    // Vertical extent of the cavity proper from rays up and down at mid-length.
    for x in [30.0, 45.0, 60.0] {
        let p = Point3::new(x, 1.0, 0.0);
        let down = height_above_floor(&tris, &p).expect("floor below");
        let up = ray_hit(&tris, &p, Vector3::z()).expect("roof above");
        assert!(
            (-15.0..=-12.0).contains(&-down),
            "floor at z = {} (x = {x})",
            -down
        );
        assert!(
            (30.0..=35.0).contains(&(up + down)),
            "height {} (x = {x})",
            up + down
        );
        // Width from horizontal rays 3 mm above the floor and high under the roof:
        // wide at the floor, narrowing upward.
        let width = |z: f64| {
            let q = Point3::new(x, 1.0, z);
            let lat = ray_hit(&tris, &q, Vector3::y()).expect("lateral wall");
            let med = ray_hit(&tris, &q, -Vector3::y()).expect("septum");
            lat + med
        };
        let (w_floor, w_high) = (width(-down + 3.0), width(15.0));
        println!(
            "x = {x}: floor {:.2}, height {:.2}, width {w_floor:.2} / {w_high:.2}",
            -down,
            up + down
        );
        assert!(
            (12.0..=16.0).contains(&w_floor),
            "floor width {w_floor} (x = {x})"
        );
        assert!(w_high < 0.75 * w_floor, "width high up {w_high} (x = {x})");
    }
}

#[test]
fn wire_path_runs_four_mm_above_the_floor_and_clears_the_surface() {
    let tris = mesh();
    let path = path_points();
    assert!(
        (12..=20).contains(&path.len()),
        "{} path points",
        path.len()
    );
    assert!((path[0].x - 15.0).abs() < 1.0 && (path[path.len() - 1].x - 75.0).abs() < 1.0);
    for p in &path {
        let h = height_above_floor(&tris, p).expect("floor below the path");
        assert!(
            (h - 4.0).abs() < 0.05,
            "path point {p} is {h} mm above the floor"
        );
    }
    // Not straight: lateral and vertical deviation from the end-to-end chord.
    let (a, b) = (path[0], path[path.len() - 1]);
    let chord = (b - a).normalize();
    let dev = path.iter().map(|p| (p - a) - chord * (p - a).dot(&chord));
    let (dy, dz) = dev.fold((0.0f64, 0.0f64), |(y, z), d| {
        (y.max(d.y.abs()), z.max(d.z.abs()))
    });
    assert!(
        dy > 1.0 && dz > 0.3,
        "path deviation from straight: y {dy}, z {dz}"
    );
    let min = dense_path(&path)
        .iter()
        .map(|p| distance_to_mesh(&tris, p).0)
        .fold(f64::INFINITY, f64::min);
    println!("path clearance: min {min:.3} mm");
    assert!(min >= REQUIRED_CLEARANCE_MM, "path clearance {min} mm");
}

/// The pose family of `docs/phantom.md`: the shaft axis passes through the aperture
/// centre `a` (the origin), the tip lies on `p`, and the bend lies in the vertical
/// plane through `a` and `p` with the tip segment bent downward. Returns the bend
/// point and the unit shaft direction (from the aperture towards the bend).
fn pose_through_aperture(p: &Point3<f64>) -> (Point3<f64>, Vector3<f64>) {
    let a = Point3::origin();
    let bend = BEND_DEG.to_radians();
    let dist = (p - a).norm();
    let u = (p - a) / dist;
    let w = (Vector3::z() - u * u.z).normalize();
    // Triangle a-B-p with |Bp| = TIP_LEN_MM and interior angle pi - bend at B.
    let beta = (TIP_LEN_MM * bend.sin() / dist).asin();
    let len = -TIP_LEN_MM * bend.cos() + (dist * dist - (TIP_LEN_MM * bend.sin()).powi(2)).sqrt();
    let s = u * beta.cos() + w * beta.sin();
    (a + s * len, s)
}

#[test]
fn bent_pointer_through_the_nostril_clears_the_cavity_for_every_path_point() {
    let tris = mesh();
    let path = path_points();
    // Tip positions along the whole wire: the polyline through the samples, at most
    // 1 mm apart (the samples included).
    let mut tips = vec![path[0]];
    for w in path.windows(2) {
        let n = (w[1] - w[0]).norm().ceil() as usize;
        tips.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * (k as f64 / n as f64)));
    }
    let (mut min_tip, mut min_shaft) = (f64::INFINITY, f64::INFINITY);
    for p in &tips {
        let (b, s) = pose_through_aperture(p);
        let d = (p - b) / TIP_LEN_MM;
        // The construction really is the tool: segment length and bend angle.
        assert!(((p - b).norm() - TIP_LEN_MM).abs() < 1e-9);
        assert!((s.dot(&d).acos().to_degrees() - BEND_DEG).abs() < 1e-9);
        // The shaft crosses the aperture plane x = 0 at the centre of the nostril.
        let t0 = b.x / s.x;
        let cross = b - s * t0;
        assert!(t0 > 0.0 && t0 < SHAFT_LEN_MM && cross.coords.norm() < 1e-9);
        let n_tip = (TIP_LEN_MM / STEP_MM).round() as usize;
        for k in 0..=n_tip {
            let q = b + d * (TIP_LEN_MM * k as f64 / n_tip as f64);
            min_tip = min_tip.min(distance_to_mesh(&tris, &q).0);
        }
        // Shaft axis points inside the cavity (x >= 0) only.
        let n_shaft = (SHAFT_LEN_MM / STEP_MM).round() as usize;
        for k in 0..=n_shaft {
            let q = b - s * (SHAFT_LEN_MM * k as f64 / n_shaft as f64);
            if q.x < 0.0 {
                break;
            }
            min_shaft = min_shaft.min(distance_to_mesh(&tris, &q).0);
        }
    }
    println!("tool axis clearance: tip segment {min_tip:.3} mm, shaft {min_shaft:.3} mm");
    assert!(
        min_tip >= REQUIRED_CLEARANCE_MM,
        "tip segment clearance {min_tip} mm"
    );
    assert!(
        min_shaft >= REQUIRED_CLEARANCE_MM,
        "shaft clearance {min_shaft} mm"
    );
    // Not trivial: the turbinate comes within a few mm, so constraints become active.
    assert!(min_tip.min(min_shaft) < REQUIRED_CLEARANCE_MM + 1.0);
}

#[test]
fn five_non_coplanar_fiducials_outside_the_cavity_around_the_path() {
    let tris = mesh();
    let text = String::from_utf8(read_asset("nasal_phantom_fiducials.csv")).expect("utf-8");
    let fid = parse_csv(&text, "name,x_mm,y_mm,z_mm", 1);
    assert_eq!(fid.len(), 5);
    for (name, p) in &fid {
        let (d, i) = distance_to_mesh(&tris, p);
        let n = winding_normal(&tris[i]);
        let c = closest_on_triangle(p, &tris[i].v);
        // Normals point into the cavity: a point outside lies behind its closest face.
        assert!(
            d > 5.0 && (p - c).dot(&n) < 0.0,
            "{name} not outside (d = {d})"
        );
    }
    for (i, (na, a)) in fid.iter().enumerate() {
        for (nb, b) in &fid[i + 1..] {
            let d = (a - b).norm();
            assert!((40.0..=80.0).contains(&d), "{na}-{nb} {d} mm apart");
        }
    }
    let centroid = fid.iter().fold(Vector3::zeros(), |s, (_, p)| s + p.coords) / 5.0;
    let cov = fid.iter().fold(Matrix3::zeros(), |m, (_, p)| {
        let r = p.coords - centroid;
        m + r * r.transpose()
    }) / 5.0;
    let eig = cov.symmetric_eigen().eigenvalues;
    let rms_off_plane = eig.min().sqrt();
    assert!(
        rms_off_plane > 10.0,
        "fiducials nearly coplanar: {rms_off_plane} mm"
    );
    let path = path_points();
    let path_centroid = path.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / path.len() as f64;
    let offset = (path_centroid - centroid).norm();
    assert!(
        offset < 5.0,
        "fiducial centroid {offset} mm from the path centroid"
    );
}

#[test]
fn lateral_wall_carries_three_turbinate_ridges() {
    let tris = mesh();
    // Lateral wall position y(z) at mid-length, from horizontal rays towards +y.
    let x = 45.0;
    let profile: Vec<(f64, f64)> = (0..=112)
        .map(|k| {
            let z = -11.0 + 0.25 * k as f64;
            let p = Point3::new(x, 1.0, z);
            (
                z,
                1.0 + ray_hit(&tris, &p, Vector3::y()).expect("lateral wall"),
            )
        })
        .collect();
    // A ridge crest is a local minimum of y(z) that protrudes at least 2 mm beyond
    // the wall on both sides (the maxima above and below it).
    let mut crests = Vec::new();
    for k in 1..profile.len() - 1 {
        let (z, y) = profile[k];
        if y < profile[k - 1].1 && y <= profile[k + 1].1 {
            let below = profile[..k]
                .iter()
                .map(|q| q.1)
                .fold(f64::NEG_INFINITY, f64::max);
            let above = profile[k..]
                .iter()
                .map(|q| q.1)
                .fold(f64::NEG_INFINITY, f64::max);
            if below.min(above) - y >= 2.0 {
                crests.push((z, y, below.min(above) - y));
            }
        }
    }
    println!("turbinate crests at x = {x} mm (z, y, protrusion): {crests:?}");
    assert_eq!(crests.len(), 3, "crests {crests:?}");
    // Inferior, middle, superior: ordered upward and all above the floor.
    assert!(crests[0].0 > -8.0 && crests[2].0 < 16.0);
}
