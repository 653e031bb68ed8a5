//! Deterministic generation of the synthetic nasal-cavity phantom.
//!
//! Shared by vf-core's `make_phantom` example (which writes the files), the integration
//! test `phantom` (which regenerates them in memory and compares them byte for byte
//! with the committed assets) and the `scaling` benchmark (which resamples the cavity).
//! See `docs/phantom.md`.
//!
//! Everything is in millimetres in the phantom ("ct") frame: origin at the centre
//! of the nostril aperture, +x posterior (into the nose), +y to the patient's left,
//! +z up. The model is the left nasal half: the septum (medial wall) is on the -y
//! side, the lateral wall with the turbinates on the +y side.
//!
//! The cavity is a tube swept along +x. Each cross-section (a plane x = const) is a
//! closed curve around a centre (yc(x), zc(x)) whose height is strictly monotone
//! along each of its two sides (lateral wall, septum), so every horizontal line meets
//! it exactly twice and the lateral wall stays lateral of the septum: each section is
//! a simple curve, the sections are stacked at increasing x, and the swept surface
//! cannot intersect itself. The tube is open at x = 0 (the nostril aperture) and is
//! closed posteriorly by a dome of scaled copies of the last section (the face of
//! the sphenoid).

use std::f64::consts::PI;

/// Text of the 80-byte binary-STL header (padded with spaces).
const STL_HEADER: &str = "vf-core make_phantom v1: synthetic left nasal cavity, ct frame, mm";

/// Number of vertices around each cross-section.
const N_AROUND: usize = 100;
/// Number of tube segments from the nostril (x = 0) to the start of the dome.
const N_TUBE: usize = 80;
/// Number of rings in the posterior dome (the last one collapses to the apex).
const N_DOME: usize = 8;
/// x of the end of the tube part, where the posterior dome begins (mm).
const X_TUBE_END: f64 = 78.0;
/// Depth of the posterior dome along +x (mm): the wall apex is at 78 + 5 = 83 mm.
const DOME_DEPTH: f64 = 5.0;
/// Length of the vestibule, over which the nostril ellipse widens into the cavity (mm).
const X_VESTIBULE: f64 = 14.0;
/// Nostril aperture half-width along y (mm): the opening is 10 mm wide.
const NOSTRIL_HALF_WIDTH: f64 = 5.0;
/// Nostril aperture half-height along z (mm): the opening is 16 mm tall.
const NOSTRIL_HALF_HEIGHT: f64 = 8.0;
/// Height of the wire path above the floor (mm).
const PATH_HEIGHT_ABOVE_FLOOR: f64 = 4.0;
/// Number of wire path samples.
const N_PATH: usize = 16;
/// x of the first and the last path sample (mm).
const PATH_X_RANGE: (f64, f64) = (15.0, 75.0);
/// Vertex coordinates are rounded to multiples of 2^-10 mm (exact in f32), so that
/// last-bit differences of `sin`/`exp` between platforms almost never change a byte.
const QUANTUM: f64 = 1024.0;

/// The three phantom files, as bytes ready to be written.
pub struct PhantomFiles {
    /// `nasal_phantom.stl`: binary STL, normals pointing into the cavity.
    pub stl: Vec<u8>,
    /// `nasal_phantom_path.csv`: header `x_mm,y_mm,z_mm`, one wire sample per line.
    pub path_csv: String,
    /// `nasal_phantom_fiducials.csv`: header `name,x_mm,y_mm,z_mm`.
    pub fiducials_csv: String,
}

/// Generates the phantom mesh, the wire path and the fiducials.
pub fn generate() -> PhantomFiles {
    PhantomFiles {
        stl: stl_bytes(&triangles()),
        path_csv: path_csv(),
        fiducials_csv: fiducials_csv(),
    }
}

/// Hermite smoothstep from 0 (at `a`) to 1 (at `b`), C1 continuous.
fn smoothstep(a: f64, b: f64, x: f64) -> f64 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Smooth bump in x: 0 outside `[a, d]`, 1 on `[b, c]`, smoothstep ramps between.
fn plateau(a: f64, b: f64, c: f64, d: f64, x: f64) -> f64 {
    smoothstep(a, b, x) * (1.0 - smoothstep(c, d, x))
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Weight of the vestibule blend: 0 at the nostril, 1 in the cavity proper.
fn blend(x: f64) -> f64 {
    smoothstep(0.0, X_VESTIBULE, x)
}

/// Floor height of the cavity proper along its midline (mm): a shallow trough.
fn floor_cavity(x: f64) -> f64 {
    -13.0 - 1.2 * (PI * (x - 5.0) / 80.0).sin()
}

/// Roof height of the cavity proper (mm).
fn roof_cavity(x: f64) -> f64 {
    19.0 + 1.5 * (PI * (x - 10.0) / 70.0).sin()
}

/// Centre (yc, zc) and half-height of the cross-section at `x`.
fn section_frame(x: f64) -> (f64, f64, f64) {
    let b = blend(x);
    let floor = lerp(-NOSTRIL_HALF_HEIGHT, floor_cavity(x), b);
    let roof = lerp(NOSTRIL_HALF_HEIGHT, roof_cavity(x), b);
    let yc = b * (0.6 + 0.8 * (PI * x / 90.0).sin());
    (yc, 0.5 * (floor + roof), 0.5 * (roof - floor))
}

/// One turbinate: a ridge on the lateral wall centred at height `z(x)`.
struct Ridge {
    /// Protrusion into the cavity at full size (mm), before the section's across
    /// factor `|cos th|^(2/p)` (about 0.9 at the ridge heights).
    height: f64,
    /// Vertical scale `w` of the profile `exp(-((z - z_crest) / w)^2)` (mm).
    width: f64,
    /// Height of the ridge crest at x = 40 mm (mm) and its slope along x (mm/mm).
    z40: f64,
    z_slope: f64,
    /// Anterior start, full-size start, full-size end and posterior end along x (mm).
    extent: [f64; 4],
}

const RIDGES: [Ridge; 3] = [
    // Inferior turbinate: the largest, close above the floor; it bounds the shaft.
    Ridge {
        height: 4.5,
        width: 2.6,
        z40: -4.5,
        z_slope: 0.02,
        extent: [12.0, 24.0, 64.0, 76.0],
    },
    // Middle turbinate.
    Ridge {
        height: 4.0,
        width: 2.4,
        z40: 4.0,
        z_slope: 0.03,
        extent: [22.0, 34.0, 66.0, 77.0],
    },
    // Superior turbinate: the smallest, high on the wall, in the posterior half.
    Ridge {
        height: 4.0,
        width: 2.0,
        z40: 11.0,
        z_slope: 0.03,
        extent: [28.0, 40.0, 68.0, 77.0],
    },
];

/// Point (y, z) of the cross-section at `x` for the contour parameter `th` (rad),
/// before the dome scaling.
///
/// The height is `z = zc + h sin(th)`, strictly increasing in `th` on each side, so
/// every horizontal line meets the contour exactly twice: once on the lateral wall
/// (`cos(th) > 0`, +y) and once on the medial wall (the septum, -y). The walls are
/// `y = yc + w(z) |cos th|^(2/p)` with a superellipse exponent `p` (a flat-bottomed,
/// round floor), minus the turbinate ridges on the lateral side and plus the septal
/// deviation on the medial side, both scaled by the same factor so that the lateral
/// wall stays strictly lateral of the medial one.
fn section_point(x: f64, th: f64) -> (f64, f64) {
    let b = blend(x);
    let (yc, zc, half_h) = section_frame(x);
    let (s, c) = th.sin_cos();
    let z = zc + half_h * s;
    // Superellipse exponent: 2 (an ellipse) at the nostril, boxier in the cavity.
    let p = lerp(2.0, 3.5, b);
    let across = c.abs().powf(2.0 / p);
    // Wall half-widths narrow upward: wide at the floor, narrow under the roof.
    let up = (0.5 * (1.0 + s)).powf(1.5);
    if c >= 0.0 {
        let w_floor = lerp(NOSTRIL_HALF_WIDTH, 9.5 + 0.5 * (PI * x / 80.0).sin(), b);
        let w_roof = lerp(NOSTRIL_HALF_WIDTH, 3.2, b);
        let mut ridges = 0.0;
        for r in &RIDGES {
            let [a0, a1, a2, a3] = r.extent;
            let zr = r.z40 + r.z_slope * (x - 40.0);
            let amp = r.height * plateau(a0, a1, a2, a3, x);
            ridges += amp * (-((z - zr) / r.width).powi(2)).exp();
        }
        (yc + across * (lerp(w_floor, w_roof, up) - ridges), z)
    } else {
        let w_floor = lerp(NOSTRIL_HALF_WIDTH, 8.0, b);
        let w_roof = lerp(NOSTRIL_HALF_WIDTH, 2.4, b);
        // Septum: a gentle deviation bulging laterally at mid height.
        let septum = b * 0.9 * (PI * x / 85.0).sin() * (-((z - 4.0) / 9.0).powi(2)).exp();
        (yc - across * (lerp(w_floor, w_roof, up) - septum), z)
    }
}

/// Surface point of the section at `x_section`, placed at `x_out` and scaled about
/// the section centre by `scale` (the posterior dome).
fn surface_point(x_section: f64, x_out: f64, scale: f64, th: f64) -> [f64; 3] {
    let (yc, zc, _) = section_frame(x_section);
    let (y, z) = section_point(x_section, th);
    [x_out, yc + scale * (y - yc), zc + scale * (z - zc)]
}

fn quantise(p: [f64; 3]) -> [f64; 3] {
    p.map(|v| (v * QUANTUM).round() / QUANTUM)
}

/// Sampling density of the surface: vertices per ring, rings along the tube, rings
/// of the dome. The committed phantom uses [`Resolution::DEFAULT`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Resolution {
    /// Vertices around each cross-section.
    pub n_around: usize,
    /// Rings from the nostril to the end of the tube.
    pub n_tube: usize,
    /// Rings of the posterior dome.
    pub n_dome: usize,
}

impl Resolution {
    /// The committed phantom's sampling (17,500 triangles).
    pub const DEFAULT: Resolution = Resolution {
        n_around: N_AROUND,
        n_tube: N_TUBE,
        n_dome: N_DOME,
    };

    /// The same surface sampled for about `triangles` triangles (both directions
    /// refined alike), for benchmarks of time against mesh size
    /// (`benches/scaling.rs`; the generator and its test do not call it).
    #[allow(dead_code)]
    pub fn for_triangles(triangles: usize) -> Resolution {
        let s = (triangles as f64 / 17_500.0).sqrt();
        let r = |v: usize| ((v as f64 * s).round() as usize).max(3);
        Resolution {
            n_around: r(N_AROUND),
            n_tube: r(N_TUBE),
            n_dome: r(N_DOME),
        }
    }
}

/// All triangles in their fixed order at the committed resolution.
fn triangles() -> Vec<[[f64; 3]; 3]> {
    triangles_at(Resolution::DEFAULT)
}

/// All triangles in their fixed order, wound so that the normal
/// `(b - a) x (c - a)` points into the cavity, at any sampling density of the same
/// analytic surface.
pub fn triangles_at(res: Resolution) -> Vec<[[f64; 3]; 3]> {
    let (n_around, n_tube, n_dome) = (res.n_around, res.n_tube, res.n_dome);
    let angle = |k: usize| 2.0 * PI * k as f64 / n_around as f64;
    // Rings of vertices, from the nostril to the last dome ring, then the apex.
    let mut rings: Vec<Vec<[f64; 3]>> = Vec::with_capacity(n_tube + n_dome);
    for i in 0..=n_tube {
        let x = X_TUBE_END * i as f64 / n_tube as f64;
        rings.push(
            (0..n_around)
                .map(|k| quantise(surface_point(x, x, 1.0, angle(k))))
                .collect(),
        );
    }
    for j in 1..n_dome {
        let phi = 0.5 * PI * j as f64 / n_dome as f64;
        let x = X_TUBE_END + DOME_DEPTH * phi.sin();
        rings.push(
            (0..n_around)
                .map(|k| quantise(surface_point(X_TUBE_END, x, phi.cos(), angle(k))))
                .collect(),
        );
    }
    let (yc, zc, _) = section_frame(X_TUBE_END);
    let apex = quantise([X_TUBE_END + DOME_DEPTH, yc, zc]);

    let mut tris = Vec::with_capacity(2 * n_around * rings.len());
    for w in rings.windows(2) {
        let (r0, r1) = (&w[0], &w[1]);
        for k in 0..n_around {
            let k1 = (k + 1) % n_around;
            tris.push([r0[k], r1[k], r0[k1]]);
            tris.push([r1[k], r1[k1], r0[k1]]);
        }
    }
    if let Some(last) = rings.last() {
        for k in 0..n_around {
            tris.push([last[k], apex, last[(k + 1) % n_around]]);
        }
    }
    tris
}

/// Binary STL: 80-byte header, u32 count, then per triangle the unit normal and
/// three vertices as little-endian f32 and a zero attribute word.
fn stl_bytes(tris: &[[[f64; 3]; 3]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(84 + 50 * tris.len());
    let mut header = [b' '; 80];
    header[..STL_HEADER.len()].copy_from_slice(STL_HEADER.as_bytes());
    out.extend_from_slice(&header);
    let count = u32::try_from(tris.len()).unwrap_or(u32::MAX);
    out.extend_from_slice(&count.to_le_bytes());
    for [a, b, c] in tris {
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        for value in n.map(|v| if len > 0.0 { v / len } else { 0.0 }) {
            out.extend_from_slice(&(value as f32).to_le_bytes());
        }
        for p in [a, b, c] {
            for value in p {
                out.extend_from_slice(&(*value as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

/// Height of the analytic floor below the point (x, y) (mm), found by bisection on
/// the bottom of the cross-section, where y grows monotonically with the parameter.
fn floor_height(x: f64, y: f64) -> f64 {
    let (mut lo, mut hi) = (-0.5 * PI - 0.8, -0.5 * PI + 0.8);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if section_point(x, mid).0 < y {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    section_point(x, 0.5 * (lo + hi)).1
}

/// Lateral position of the wire (mm): it wanders towards the lateral wall under the
/// inferior turbinate in the middle of the path, then back towards the midline.
fn path_y(x: f64) -> f64 {
    let t = (x - PATH_X_RANGE.0) / (PATH_X_RANGE.1 - PATH_X_RANGE.0);
    0.4 + 2.6 * (PI * t).sin() + 0.8 * (2.0 * PI * t).sin()
}

fn path_points() -> Vec<[f64; 3]> {
    (0..N_PATH)
        .map(|j| {
            let t = j as f64 / (N_PATH - 1) as f64;
            let x = lerp(PATH_X_RANGE.0, PATH_X_RANGE.1, t);
            let y = path_y(x);
            [x, y, floor_height(x, y) + PATH_HEIGHT_ABOVE_FLOOR]
        })
        .collect()
}

fn path_csv() -> String {
    let mut s = String::from("x_mm,y_mm,z_mm\n");
    for [x, y, z] in path_points() {
        s.push_str(&format!("{x:.3},{y:.3},{z:.3}\n"));
    }
    s
}

/// Fiducial positions (mm): on the outer face and skull around the nasal half,
/// chosen so that their centroid lies close to the middle of the wire path.
const FIDUCIALS: [(&str, [f64; 3]); 5] = [
    ("F1_nasion", [14.0, -6.0, 26.0]),
    ("F2_left_zygoma", [40.0, 34.0, -12.0]),
    ("F3_right_maxilla", [28.0, -30.0, -24.0]),
    ("F4_hard_palate", [56.0, 2.0, -40.0]),
    ("F5_left_pterygoid", [80.0, 18.0, 6.0]),
];

fn fiducials_csv() -> String {
    let mut s = String::from("name,x_mm,y_mm,z_mm\n");
    for (name, [x, y, z]) in FIDUCIALS {
        s.push_str(&format!("{name},{x:.3},{y:.3},{z:.3}\n"));
    }
    s
}
