//! Initialisation of a run (paper section 4.4: "We fit a base mesh on the
//! first frame for initialization"): the template placed on the subject of
//! the first frame (the model is then started on it by
//! [`super::model_init`]).
//!
//! The template is the dataset's `template.glb` (millimetres, head space:
//! facing +z, y up), or a head-sized procedural ellipsoid with about
//! `n_mesh` vertices. It gets a similarity transform (uniform scale,
//! rotation, translation) from the first frame, by the first of:
//!
//! 1. **head_pose**: the frame record's known pose (synthetic data,
//!    Multiface's tracked pose): `x_world = R x_head + t`, scale 1.
//! 2. **visual_hull**: with background plates, each camera's silhouette is
//!    where the image differs from its plate by more than a quarter of the
//!    difference's 99th percentile (and 0.01); a 64^3 grid over a 640 mm
//!    cube around the cameras' convergence point is carved (a point stays
//!    when every camera that sees it sees foreground there, and at least
//!    two see it). The template's top is put on the hull's top, its x/z
//!    centre on the centroid of the hull's top `template height` band, and
//!    (procedural template only) its size scaled to the band's width,
//!    clamped to `[0.7, 1.4]`.
//! 3. **camera_convergence**: no plates and no pose: the point nearest every
//!    camera's optical axis (least squares), native size.
//!
//! Without a pose the template is turned about +y to face the front
//! encoder camera. Model space is then centred on the placed template:
//! `x_world = volradius * x_model + origin`, `origin` = the template's
//! bounding-box centre, so the marcher's `[-1, 1]^3` cube surrounds the head.

use anyhow::{Result, bail};
use glam::{DMat3, DVec3, Vec3};
use travatar_core::dataset::mask::plate_difference;
use travatar_core::dataset::{Backgrounds, Dataset};
use travatar_core::mesh::{Mesh, procedural};
use travatar_core::rig::Camera;

use crate::run::TemplateFit;

/// The template placed on the subject.
#[derive(Clone, Debug)]
pub struct PlacedTemplate {
    /// The mesh in world millimetres.
    pub mesh: Mesh,
    /// How it was placed.
    pub fit: TemplateFit,
    /// Model-space origin in world mm (the placed template's box centre).
    pub origin: DVec3,
}

/// The template mesh: the dataset's, or a procedural head with about
/// `n_mesh` vertices. Returns it and its source name.
pub fn template_mesh(ds: &Dataset, n_mesh: usize) -> Result<(Mesh, String)> {
    if let Some(m) = ds.template()? {
        return Ok((m, "dataset".into()));
    }
    // ellipsoid(rings, segments) has about (rings + 1) * segments vertices.
    let rings = (((n_mesh as f64) / 1.4).sqrt().round() as usize).max(4);
    let segments = ((rings as f64) * 1.4).round() as usize;
    Ok((procedural::head(rings, segments), "procedural".into()))
}

fn bbox(points: impl Iterator<Item = DVec3>) -> (DVec3, DVec3) {
    points.fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p), hi.max(p)),
    )
}

/// The point nearest every camera's optical axis (least squares); the
/// origin when the axes are (nearly) parallel.
pub fn convergence_point(cams: &[&Camera]) -> DVec3 {
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for c in cams {
        let d = c.forward().normalize();
        let p = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += p;
        b += p * c.centre();
    }
    if a.determinant().abs() < 1e-9 {
        return DVec3::ZERO;
    }
    a.inverse() * b
}

/// Foreground masks of frame `frame` by background difference
/// ([`plate_difference`], undilated).
fn silhouettes(ds: &Dataset, cams: &[&Camera], frame: u64) -> Result<Vec<Vec<bool>>> {
    cams.iter()
        .map(|c| {
            let img = ds.image(&c.name, frame)?;
            let bg = ds.background(&c.name, frame)?;
            Ok(plate_difference(&img, &bg)?)
        })
        .collect()
}

/// Carves the visual hull; its points (world mm).
fn visual_hull(cams: &[&Camera], masks: &[Vec<bool>], centre: DVec3) -> Vec<DVec3> {
    const N: usize = 64;
    const SIDE: f64 = 640.0;
    let mut pts = Vec::new();
    for k in 0..N {
        for j in 0..N {
            for i in 0..N {
                let p = centre
                    + (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * (SIDE / N as f64)
                    - DVec3::splat(SIDE / 2.0);
                let mut seen = 0;
                let mut keep = true;
                for (c, m) in cams.iter().zip(masks) {
                    let Some(px) = c.project(p) else { continue };
                    let (x, y) = (px.x.round(), px.y.round());
                    if x < 0.0 || y < 0.0 || x >= c.width as f64 || y >= c.height as f64 {
                        continue;
                    }
                    seen += 1;
                    if !m[y as usize * c.width as usize + x as usize] {
                        keep = false;
                        break;
                    }
                }
                if keep && seen >= 2 {
                    pts.push(p);
                }
            }
        }
    }
    pts
}

/// Places `mesh` (template mm, head space) on the subject of the dataset's
/// first frame; `front` is the camera the face should turn to.
pub fn place_template(
    ds: &Dataset,
    mut mesh: Mesh,
    source: String,
    front: &Camera,
) -> Result<PlacedTemplate> {
    let first = &ds.frames()[0];
    let cams: Vec<&Camera> = ds.rig().cameras.iter().collect();
    let tb = bbox(mesh.positions.iter().map(|p| p.as_dvec3()));
    let t_centre = (tb.0 + tb.1) / 2.0;
    let t_size = tb.1 - tb.0;
    if !t_size.is_finite() || t_size.min_element() <= 0.0 {
        bail!("the template mesh is degenerate (bounding box {t_size:?} mm)");
    }
    // Yaw that turns +z towards the front camera, seen from `at`.
    let facing = |at: DVec3| {
        let d = front.centre() - at;
        DMat3::from_rotation_y(d.x.atan2(d.z))
    };
    let (method, scale, rot, trans) = if let Some(pose) = &first.head_pose {
        let r = pose.r;
        let rot = DMat3::from_cols(
            DVec3::new(r[0][0], r[1][0], r[2][0]),
            DVec3::new(r[0][1], r[1][1], r[2][1]),
            DVec3::new(r[0][2], r[1][2], r[2][2]),
        );
        ("head_pose", 1.0, rot, DVec3::from(pose.t))
    } else {
        let conv = convergence_point(&cams);
        let hull = if ds.manifest().backgrounds != Backgrounds::None {
            let masks = silhouettes(ds, &cams, first.index)?;
            visual_hull(&cams, &masks, conv)
        } else {
            Vec::new()
        };
        if hull.len() >= 8 {
            let (lo, hi) = bbox(hull.iter().copied());
            let band: Vec<DVec3> = hull
                .iter()
                .copied()
                .filter(|p| p.y >= hi.y - t_size.y)
                .collect();
            let (blo, bhi) = bbox(band.iter().copied());
            let c = band.iter().sum::<DVec3>() / band.len() as f64;
            let scale = if source == "procedural" {
                ((bhi.x - blo.x).max(bhi.z - blo.z) / t_size.x.max(t_size.z)).clamp(0.7, 1.4)
            } else {
                1.0
            };
            let _ = lo;
            let rot = facing(c);
            // Template box centre goes to (c.x, hi.y - scale * size.y / 2, c.z).
            let target = DVec3::new(c.x, hi.y - scale * t_size.y / 2.0, c.z);
            ("visual_hull", scale, rot, target - rot * (t_centre * scale))
        } else {
            let rot = facing(conv);
            ("camera_convergence", 1.0, rot, conv - rot * t_centre)
        }
    };
    for p in &mut mesh.positions {
        *p = (rot * (p.as_dvec3() * scale) + trans).as_vec3();
    }
    for m in &mut mesh.morph_targets {
        for d in &mut m.deltas {
            *d = (rot * (d.as_dvec3() * scale)).as_vec3();
        }
    }
    let (lo, hi) = bbox(mesh.positions.iter().map(|p| p.as_dvec3()));
    let origin = (lo + hi) / 2.0;
    let cols = rot.to_cols_array_2d();
    Ok(PlacedTemplate {
        mesh,
        fit: TemplateFit {
            method: method.into(),
            source,
            scale,
            rotation: [
                [cols[0][0], cols[1][0], cols[2][0]],
                [cols[0][1], cols[1][1], cols[2][1]],
                [cols[0][2], cols[1][2], cols[2][2]],
            ],
            translation: trans.to_array(),
            origin: origin.to_array(),
        },
        origin,
    })
}

/// The placed template's vertices in model units: `(x - origin) / volradius`.
pub fn model_units(mesh: &Mesh, origin: DVec3, volradius: f32) -> Vec<Vec3> {
    let o = origin.as_vec3();
    mesh.positions
        .iter()
        .map(|p| (*p - o) / volradius)
        .collect()
}

/// The capture's mean radiance per unit of mean light: over up to 8 frames
/// spread through the dataset and every camera in `cameras`, the mean value
/// of the foreground pixels (where the image differs from its plate by more
/// than 0.02 of the image's maximum in some channel; every pixel without
/// plates) divided by the frame's mean light intensity: the run's
/// `AvatarConfig::radiance_per_light`, so that the first renders have the
/// subject's brightness. 0.5 when nothing is measurable; an error that
/// names the dataset, frames and cameras when the images examined are black.
pub fn radiance_per_light(ds: &Dataset, cameras: &[String]) -> Result<f32> {
    let frames = ds.frames();
    let picks: Vec<usize> = (0..8.min(frames.len()))
        .map(|i| i * frames.len() / 8.min(frames.len()).max(1))
        .collect();
    let plates = ds.manifest().backgrounds != Backgrounds::None;
    let (mut sum, mut count) = (0.0f64, 0usize);
    let (mut brightest, mut examined) = (0.0f32, 0usize);
    for &fi in &picks {
        let f = &frames[fi];
        let mean_light =
            f.light.iter().map(|&v| v as f64).sum::<f64>() / f.light.len().max(1) as f64;
        if mean_light <= 0.0 {
            continue;
        }
        for cam in cameras {
            let img = ds.image(cam, f.index)?;
            let bg = if plates {
                Some(ds.background(cam, f.index)?)
            } else {
                None
            };
            let ch = img.channels as usize;
            let max = img.data.iter().copied().fold(0.0f32, f32::max);
            brightest = brightest.max(max);
            examined += 1;
            let peak = max.max(1e-6);
            for (p, px) in img.data.chunks_exact(ch).enumerate() {
                let fg = match &bg {
                    Some(b) => {
                        let bc = b.channels as usize;
                        let bp = &b.data[p * bc..p * bc + bc];
                        px.iter()
                            .enumerate()
                            .any(|(c, &v)| (v - bp[c.min(bc - 1)]).abs() > 0.02 * peak)
                    }
                    None => true,
                };
                if fg {
                    let v = px.iter().map(|&v| v as f64).sum::<f64>() / ch as f64;
                    sum += v / mean_light;
                    count += 1;
                }
            }
        }
    }
    let examined_what = || {
        let indices: Vec<String> = picks.iter().map(|&i| frames[i].index.to_string()).collect();
        format!(
            "frames {} of cameras {}",
            indices.join(", "),
            cameras.join(", ")
        )
    };
    if examined > 0 && brightest <= 0.0 {
        bail!(
            "dataset {}: the images are black (every pixel is 0 in {}): an all-black capture has nothing to fit; check the exposure, the lights, the camera gains and that these are the capture's images",
            ds.dir().display(),
            examined_what()
        );
    }
    let radiance = if count == 0 {
        0.5
    } else {
        (sum / count as f64) as f32
    };
    if !(radiance.is_finite() && radiance > 0.0) {
        bail!(
            "dataset {}: the subject is black (the pixels that differ from the background plates are 0 in {}); nothing lit to fit: check the exposure, the lights and the camera gains",
            ds.dir().display(),
            examined_what()
        );
    }
    Ok(radiance)
}
