//! Generator of the paper's light stage: 356 lights on a sphere of 3.6 m
//! diameter and 24 machine-vision cameras looking at the head at the centre.
//!
//! The shipped `assets/rigs/lightstage-356.json` is [`lightstage`]'s output; a
//! test keeps the two in sync (regenerate it with
//! `travatar-capture rig --out assets/rigs/lightstage-356.json`).
//!
//! # Lights
//!
//! [`N_LIGHTS`] = 356 units on a sphere of radius [`LIGHT_RADIUS_MM`] =
//! 1800 mm centred at the origin. [`sphere_points`] places them in two
//! deterministic steps (no random numbers):
//!
//! 1. a Fibonacci (golden-angle) spiral about the world y axis: point `i` has
//!    `y = 1 - (2i + 1)/n` and azimuth `i * pi (3 - sqrt 5)`, measured from +z
//!    towards +x;
//! 2. [`RELAX_ITERATIONS`] = 800 steps of repulsion on the sphere ([`relax`]):
//!    every point is pushed along its tangent plane by the sum over all other
//!    points of `(p_i - p_j) / |p_i - p_j|^(s + 2)` (the gradient of the Riesz
//!    s-energy; `s` = [`RELAX_EXPONENT`] = 64 is so steep that only the nearest
//!    neighbours matter, which approaches maximising the smallest gap), all
//!    points at once, the most pushed one by `eta * sqrt(4 pi / n)` radians
//!    with `eta` falling geometrically from 0.02 to 0.0001 ([`RELAX_ETA`]),
//!    then projected back onto the sphere. Sums run in index order, so every
//!    run gives the same result.
//!
//! Light ids are `0..356` in rig order, which is spiral order: from the top
//! (+y) down to the bottom. Positions are rounded to 1e-6 mm.
//!
//! Measured spread ([`spread`]: the angle from each light to its nearest
//! neighbour): min 10.96°, mean 11.12°, max 11.34° (min/max 0.967). The bare
//! spiral gives min 9.40°, mean 10.21°, max 10.50°; no arrangement of 356
//! points can have a smallest gap above the hexagonal-packing bound
//! `sqrt(8 pi / (sqrt 3 n))` = 11.57°. Neighbouring lights are about
//! 1800 mm x 0.194 = 349 mm apart.
//!
//! # Cameras
//!
//! 24 cameras as in the paper: 4 colour 31 MP, 12 colour 5 MP and 8
//! monochrome 12 MP, all with 3.45 µm pixels and mounted portrait (the long
//! side of the sensor vertical), each looking at the origin (the head centre)
//! with image up = world +y. Zero distortion: the paper undistorts its images
//! after calibration, so the rig describes the undistorted images. The
//! principal point is the image centre, `((w - 1)/2, (h - 1)/2)` (OpenCV:
//! pixel centres at integer coordinates).
//!
//! | names | sensor | image (w x h) | lens | distance | field at the head |
//! |---|---|---|---|---|---|
//! | 400001-400004 | Sony IMX342 colour, 31.4 MP | 4852 x 6464 | 75 mm | 1350 mm | 301 x 401 mm |
//! | 400101-400112 | Sony IMX264 colour, 5.0 MP | 2048 x 2448 | 25 mm | 1200 mm | 339 x 405 mm |
//! | 400201-400208 | Sony IMX304 mono, 12.3 MP | 3000 x 4096 | 50 mm | 1400 mm | 290 x 396 mm |
//!
//! The subject faces world +z. A camera at azimuth `a` and elevation `e` sits
//! at `d (cos e sin a, sin e, cos e cos a)`: azimuth 0 is straight in front,
//! positive azimuth is towards +x (the subject's left), positive elevation is
//! above. Positions (azimuth, elevation) in degrees:
//!
//! - 31 MP, frontal: (0, 0), (-20, 10), (20, 10), (0, 25);
//! - 5 MP: (±45, 30), (0, 45), (0, -25), (±15, -15), (±65, -20), (±90, 20),
//!   (±60, 5);
//! - 12 MP mono: (±40, 0), (±70, 15), (±35, -25), (±90, -5).
//!
//! This covers azimuth -90..90 and elevation -25..45; no two cameras are
//! closer than 14.0° as seen from the head.

use super::{Camera, Light, RIG_VERSION, Rig};
use glam::{DMat3, DVec3};

/// Number of lights of the paper's stage.
pub const N_LIGHTS: usize = 356;
/// Radius of the light sphere in millimetres (3.6 m diameter).
pub const LIGHT_RADIUS_MM: f64 = 1800.0;
/// Repulsion steps after the spiral.
pub const RELAX_ITERATIONS: usize = 800;
/// Riesz exponent `s` of the repulsion (force ~ 1 / r^(s + 1)); a large `s`
/// approaches maximising the smallest gap.
pub const RELAX_EXPONENT: i32 = 64;
/// Step size `eta` of the repulsion: first and last step.
pub const RELAX_ETA: (f64, f64) = (0.02, 0.0001);

/// Nearest-neighbour spacing of a set of directions, in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    /// Smallest angle from a point to its nearest neighbour.
    pub min_deg: f64,
    /// Mean over points of the angle to the nearest neighbour.
    pub mean_deg: f64,
    /// Largest angle from a point to its nearest neighbour.
    pub max_deg: f64,
}

/// The angle from each direction to its nearest neighbour, summarised. The
/// directions need not be unit length; fewer than two give all zeros.
pub fn spread(dirs: &[DVec3]) -> Spread {
    if dirs.len() < 2 {
        return Spread {
            min_deg: 0.0,
            mean_deg: 0.0,
            max_deg: 0.0,
        };
    }
    let unit: Vec<DVec3> = dirs.iter().map(|d| d.normalize()).collect();
    let nn: Vec<f64> = unit
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let best = unit
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, b)| a.dot(*b))
                .fold(f64::NEG_INFINITY, f64::max);
            best.clamp(-1.0, 1.0).acos().to_degrees()
        })
        .collect();
    Spread {
        min_deg: nn.iter().copied().fold(f64::INFINITY, f64::min),
        mean_deg: nn.iter().sum::<f64>() / nn.len() as f64,
        max_deg: nn.iter().copied().fold(0.0, f64::max),
    }
}

/// The Fibonacci (golden-angle) spiral of `n` unit directions about +y, from
/// the top down (step 1 of the module's method).
pub fn fibonacci_sphere(n: usize) -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - (2 * i + 1) as f64 / n as f64;
            let r = (1.0 - y * y).max(0.0).sqrt();
            let phi = golden * i as f64;
            DVec3::new(r * phi.sin(), y, r * phi.cos())
        })
        .collect()
}

/// `n` evenly spread unit directions: the spiral of [`fibonacci_sphere`]
/// relaxed by [`relax`] with the stage's parameters (the module's method).
pub fn sphere_points(n: usize) -> Vec<DVec3> {
    let mut p = fibonacci_sphere(n);
    relax(
        &mut p,
        RELAX_ITERATIONS,
        RELAX_EXPONENT,
        RELAX_ETA.0,
        RELAX_ETA.1,
    );
    p
}

/// Spreads unit directions by `iterations` steps of Riesz repulsion with
/// exponent `s` (see the module docs): each step moves the point with the
/// largest tangential force by `eta * sqrt(4 pi / n)` radians and the others
/// proportionally less, with `eta` falling geometrically from `eta_start` to
/// `eta_end`. Deterministic: all sums run in index order.
pub fn relax(p: &mut [DVec3], iterations: usize, s: i32, eta_start: f64, eta_end: f64) {
    let n = p.len();
    if n < 2 || iterations == 0 {
        return;
    }
    let spacing = (4.0 * std::f64::consts::PI / n as f64).sqrt();
    let mut force = vec![DVec3::ZERO; n];
    for it in 0..iterations {
        let frac = it as f64 / (iterations - 1).max(1) as f64;
        let eta = eta_start * (eta_end / eta_start).powf(frac);
        for (i, f) in force.iter_mut().enumerate() {
            let mut sum = DVec3::ZERO;
            for (j, q) in p.iter().enumerate() {
                if j != i {
                    let d = p[i] - *q;
                    let r2 = d.length_squared().max(1e-24);
                    // d / |d|^(s+2) = d * (r^2)^-(s/2 + 1)
                    sum += d * r2.powi(-(s / 2 + 1));
                }
            }
            *f = sum - p[i] * sum.dot(p[i]);
        }
        let fmax = force.iter().map(|f| f.length()).fold(0.0, f64::max);
        if !(fmax > 0.0 && fmax.is_finite()) {
            break;
        }
        let gain = eta * spacing / fmax;
        for (q, f) in p.iter_mut().zip(&force) {
            *q = (*q + *f * gain).normalize();
        }
    }
}

/// The stage's lights: [`N_LIGHTS`] units at [`LIGHT_RADIUS_MM`], ids in rig
/// order, positions rounded to 1e-6 mm.
pub fn lights() -> Vec<Light> {
    sphere_points(N_LIGHTS)
        .into_iter()
        .enumerate()
        .map(|(i, d)| {
            let p = d * LIGHT_RADIUS_MM;
            let round = |v: f64| (v * 1e6).round() / 1e6;
            Light {
                id: i as u32,
                position: [round(p.x), round(p.y), round(p.z)],
            }
        })
        .collect()
}

/// A machine-vision sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// Model, for documentation.
    pub model: &'static str,
    /// Long side in pixels.
    pub long_px: u32,
    /// Short side in pixels.
    pub short_px: u32,
    /// Pixel pitch in micrometres.
    pub pixel_um: f64,
    /// Monochrome sensor.
    pub mono: bool,
}

/// Sony IMX342, 31.4 MP colour.
pub const IMX342: Sensor = Sensor {
    model: "Sony IMX342 (31.4 MP colour)",
    long_px: 6464,
    short_px: 4852,
    pixel_um: 3.45,
    mono: false,
};
/// Sony IMX264, 5.0 MP colour.
pub const IMX264: Sensor = Sensor {
    model: "Sony IMX264 (5.0 MP colour)",
    long_px: 2448,
    short_px: 2048,
    pixel_um: 3.45,
    mono: false,
};
/// Sony IMX304 (LLR), 12.3 MP monochrome.
pub const IMX304_MONO: Sensor = Sensor {
    model: "Sony IMX304LLR (12.3 MP mono)",
    long_px: 4096,
    short_px: 3000,
    pixel_um: 3.45,
    mono: true,
};

/// One camera of the stage layout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mount {
    /// Camera name (6 digits).
    pub name: &'static str,
    /// Its sensor, mounted portrait.
    pub sensor: Sensor,
    /// Lens focal length in millimetres.
    pub lens_mm: f64,
    /// Distance from the origin in millimetres.
    pub distance_mm: f64,
    /// Azimuth in degrees: 0 = +z, positive towards +x.
    pub azimuth_deg: f64,
    /// Elevation in degrees above the horizontal plane.
    pub elevation_deg: f64,
}

const fn mount(name: &'static str, sensor: Sensor, az: f64, el: f64) -> Mount {
    let (lens_mm, distance_mm) = match sensor.long_px {
        6464 => (75.0, 1350.0),
        2448 => (25.0, 1200.0),
        _ => (50.0, 1400.0),
    };
    Mount {
        name,
        sensor,
        lens_mm,
        distance_mm,
        azimuth_deg: az,
        elevation_deg: el,
    }
}

/// The 24 camera mounts of the stage, in rig order (see the module docs).
pub const MOUNTS: [Mount; 24] = [
    mount("400001", IMX342, 0.0, 0.0),
    mount("400002", IMX342, -20.0, 10.0),
    mount("400003", IMX342, 20.0, 10.0),
    mount("400004", IMX342, 0.0, 25.0),
    mount("400101", IMX264, -45.0, 30.0),
    mount("400102", IMX264, 45.0, 30.0),
    mount("400103", IMX264, 0.0, 45.0),
    mount("400104", IMX264, 0.0, -25.0),
    mount("400105", IMX264, -15.0, -15.0),
    mount("400106", IMX264, 15.0, -15.0),
    mount("400107", IMX264, -65.0, -20.0),
    mount("400108", IMX264, 65.0, -20.0),
    mount("400109", IMX264, -90.0, 20.0),
    mount("400110", IMX264, 90.0, 20.0),
    mount("400111", IMX264, -60.0, 5.0),
    mount("400112", IMX264, 60.0, 5.0),
    mount("400201", IMX304_MONO, -40.0, 0.0),
    mount("400202", IMX304_MONO, 40.0, 0.0),
    mount("400203", IMX304_MONO, -70.0, 15.0),
    mount("400204", IMX304_MONO, 70.0, 15.0),
    mount("400205", IMX304_MONO, -35.0, -25.0),
    mount("400206", IMX304_MONO, 35.0, -25.0),
    mount("400207", IMX304_MONO, -90.0, -5.0),
    mount("400208", IMX304_MONO, 90.0, -5.0),
];

impl Mount {
    /// The camera centre in world millimetres.
    pub fn centre(&self) -> DVec3 {
        let (a, e) = (
            self.azimuth_deg.to_radians(),
            self.elevation_deg.to_radians(),
        );
        DVec3::new(e.cos() * a.sin(), e.sin(), e.cos() * a.cos()) * self.distance_mm
    }

    /// The rig camera: portrait image, principal point at the centre, no
    /// distortion, looking at the origin with image up = world +y.
    pub fn camera(&self) -> Camera {
        let s = &self.sensor;
        let (width, height) = (s.short_px, s.long_px);
        let f = self.lens_mm / (s.pixel_um * 1e-3);
        let k = [
            [f, 0.0, (width as f64 - 1.0) / 2.0],
            [0.0, f, (height as f64 - 1.0) / 2.0],
            [0.0, 0.0, 1.0],
        ];
        look_at(
            self.name,
            width,
            height,
            k,
            self.centre(),
            DVec3::ZERO,
            DVec3::Y,
            s.mono,
        )
    }
}

/// An OpenCV camera at `centre` looking at `target`, with image up as close
/// to `up` as possible (camera y = down). `up` must not be parallel to the
/// viewing direction.
#[expect(
    clippy::too_many_arguments,
    reason = "a camera's full description: name, image size, intrinsics, pose and sensor kind"
)]
pub fn look_at(
    name: &str,
    width: u32,
    height: u32,
    k: [[f64; 3]; 3],
    centre: DVec3,
    target: DVec3,
    up: DVec3,
    mono: bool,
) -> Camera {
    let z = (target - centre).normalize();
    let x = z.cross(up).normalize();
    let y = z.cross(x);
    // Rows of R are the camera axes in world coordinates.
    let r = DMat3::from_cols(x, y, z).transpose();
    let t = -(r * centre);
    // `+ 0.0` turns -0.0 into 0.0, for tidier files.
    let clean = |v: DVec3| (v + DVec3::ZERO).to_array();
    Camera {
        name: name.to_string(),
        width,
        height,
        k,
        dist: [0.0; 5],
        r: [clean(x), clean(y), clean(z)],
        t: clean(t),
        mono,
    }
}

/// The stage's cameras, in rig order.
pub fn cameras() -> Vec<Camera> {
    MOUNTS.iter().map(Mount::camera).collect()
}

/// The paper's light stage: [`lights`] and [`cameras`].
pub fn lightstage() -> Rig {
    Rig {
        version: RIG_VERSION,
        units: "mm".into(),
        lights: lights(),
        cameras: cameras(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn asset_path() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/rigs/lightstage-356.json")
    }

    #[test]
    fn lights_are_on_the_sphere_and_evenly_spread() {
        let lights = lights();
        assert_eq!(lights.len(), N_LIGHTS);
        for (i, l) in lights.iter().enumerate() {
            assert_eq!(l.id as usize, i);
            let r = DVec3::from(l.position).length();
            assert!(
                (r - LIGHT_RADIUS_MM).abs() < 1e-5,
                "light {i} at radius {r}"
            );
        }
        let dirs: Vec<DVec3> = lights.iter().map(|l| DVec3::from(l.position)).collect();
        let s = spread(&dirs);
        let bare = spread(&fibonacci_sphere(N_LIGHTS));
        eprintln!("relaxed {s:?}\nspiral  {bare:?}");
        assert!(s.min_deg / s.max_deg > 0.95, "{s:?}");
        assert!(s.min_deg > 10.9 && s.max_deg < 11.5, "{s:?}");
        assert!(
            s.min_deg > bare.min_deg + 1.0,
            "relaxation did not help: {s:?} vs {bare:?}"
        );
        // The numbers stated in the module docs.
        assert!(
            (s.min_deg - 10.96).abs() < 0.01 && (s.mean_deg - 11.12).abs() < 0.01,
            "{s:?}"
        );
        assert!((s.max_deg - 11.34).abs() < 0.01, "{s:?}");
    }

    #[test]
    fn spread_of_an_octahedron() {
        let dirs = [
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ];
        let s = spread(&dirs);
        assert!((s.min_deg - 90.0).abs() < 1e-9 && (s.max_deg - 90.0).abs() < 1e-9);
        assert_eq!(spread(&[DVec3::X]).max_deg, 0.0);
    }

    #[test]
    fn generator_is_deterministic() {
        assert_eq!(lightstage(), lightstage());
    }

    #[test]
    fn cameras_match_the_paper_and_see_the_head() {
        let rig = lightstage();
        rig.validate().unwrap();
        assert_eq!(rig.cameras.len(), 24);
        let count = |w: u32, mono: bool| {
            rig.cameras
                .iter()
                .filter(|c| c.width == w && c.mono == mono)
                .count()
        };
        assert_eq!(count(4852, false), 4);
        assert_eq!(count(2048, false), 12);
        assert_eq!(count(3000, true), 8);
        // A 200 mm head at the origin, sampled on its surface.
        let head: Vec<DVec3> = fibonacci_sphere(2000)
            .into_iter()
            .map(|d| d * 100.0)
            .collect();
        for c in &rig.cameras {
            assert!(c.width < c.height, "{} is not portrait", c.name);
            assert_eq!(c.name.len(), 6);
            assert!(c.name.bytes().all(|b| b.is_ascii_digit()));
            let inside = |p: glam::DVec2| {
                p.x >= -0.5
                    && p.y >= -0.5
                    && p.x <= c.width as f64 - 0.5
                    && p.y <= c.height as f64 - 0.5
            };
            let o = c.project(DVec3::ZERO).expect("origin in front");
            assert!(
                (o.x - (c.width as f64 - 1.0) / 2.0).abs() < 1e-6,
                "{}: {o}",
                c.name
            );
            assert!(
                (o.y - (c.height as f64 - 1.0) / 2.0).abs() < 1e-6,
                "{}: {o}",
                c.name
            );
            for p in &head {
                let q = c
                    .project(*p)
                    .unwrap_or_else(|| panic!("{}: head point behind", c.name));
                assert!(inside(q), "{}: head point {p} projects to {q}", c.name);
            }
            // The head fills a good part of the frame: a 400 mm field at most
            // along the long side, 260 mm at least along the short side.
            let d = c.centre().length();
            let fy = c.k[1][1];
            let field_h = c.height as f64 / fy * d;
            let field_w = c.width as f64 / c.k[0][0] * d;
            assert!(
                field_h < 410.0 && field_w > 260.0,
                "{}: {field_w} x {field_h} mm",
                c.name
            );
            // Image up is world up: a point above the head is higher in the image.
            let top = c.project(DVec3::new(0.0, 100.0, 0.0)).unwrap();
            assert!(top.y < o.y, "{}: image is upside down", c.name);
            // On the front hemisphere, within 1.2 - 1.4 m.
            assert!(
                c.centre().z >= -1e-9 && (1199.0..1401.0).contains(&d),
                "{}",
                c.name
            );
        }
        // The frontal 31 MP camera at +z sees +x on the right of the image.
        let front = rig.camera("400001").unwrap();
        let right = front.project(DVec3::new(50.0, 0.0, 0.0)).unwrap();
        assert!(right.x > (front.width as f64 - 1.0) / 2.0);
        let dirs: Vec<DVec3> = rig.cameras.iter().map(Camera::centre).collect();
        let s = spread(&dirs);
        assert!(s.min_deg > 14.0, "cameras too close: {s:?}");
    }

    #[test]
    fn shipped_asset_matches_the_generator() {
        let path = asset_path();
        let generated = lightstage();
        if std::env::var_os("TRAVATAR_BLESS").is_some() {
            generated.save(&path).unwrap();
        }
        let shipped = Rig::load(&path).unwrap_or_else(|e| {
            panic!("{e}\n(regenerate it with TRAVATAR_BLESS=1 cargo test -p travatar-core --lib rig::stage)")
        });
        assert_eq!(shipped.lights.len(), generated.lights.len());
        assert_eq!(shipped.cameras.len(), generated.cameras.len());
        let close =
            |a: &[f64], b: &[f64], tol: f64| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol);
        for (s, g) in shipped.lights.iter().zip(&generated.lights) {
            assert_eq!(s.id, g.id);
            assert!(
                close(&s.position, &g.position, 1e-3),
                "light {}: {:?} vs {:?}",
                s.id,
                s.position,
                g.position
            );
        }
        for (s, g) in shipped.cameras.iter().zip(&generated.cameras) {
            assert_eq!(
                (&s.name, s.width, s.height, s.mono),
                (&g.name, g.width, g.height, g.mono)
            );
            let flat = |c: &Camera| {
                let mut v: Vec<f64> = c.k.iter().flatten().copied().collect();
                v.extend(c.dist);
                v.extend(c.r.iter().flatten());
                v.extend(c.t);
                v
            };
            assert!(close(&flat(s), &flat(g), 1e-9), "camera {}", s.name);
        }
    }
}
