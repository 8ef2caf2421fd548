//! Where an avatar sits in the capture when no encoder tracks it: the
//! model-space origin, and each frame's head pose from the dataset's
//! records relative to the first frame (on which the template was placed).
//! The one definition of that relative pose: eval drives packages with it
//! and the trainer's known-pose term pulls the encoder towards it.
//!
//! A run knows its origin (`run.json`). A package does not record one: its
//! template is the placed template less the origin, so the origin is found
//! again by placing the dataset's `template.glb` with the first frame's
//! pose, as `fit` did, and taking its bounding-box centre; the package's
//! template must then match the placed one (else the package was not
//! trained on this dataset).

use anyhow::{Context, Result, bail};
use glam::{DMat3, DVec3, Vec3};
use travatar_core::dataset::{Dataset, HeadPose};
use travatar_core::mesh::Mesh;

use super::view::Pose;

/// The farthest (mm) a package's template vertex may lie from the dataset's
/// template placed on the first frame.
pub const TEMPLATE_TOLERANCE_MM: f64 = 0.5;

/// The model's place in the capture.
#[derive(Clone, Debug)]
pub struct Placement {
    /// Model-space origin, world mm.
    pub origin: DVec3,
    /// `volradius_mm` of the model.
    pub volradius: f64,
    /// The first frame's head pose (head -> world), when the dataset
    /// records poses.
    pub first: Option<(DMat3, DVec3)>,
}

fn pose_of(p: &HeadPose) -> (DMat3, DVec3) {
    (
        DMat3::from_cols_array_2d(&p.r).transpose(),
        DVec3::from(p.t),
    )
}

impl Placement {
    /// A placement with a known origin; the first frame's pose from `ds`.
    pub fn new(ds: &Dataset, origin: DVec3, volradius: f64) -> Placement {
        Placement {
            origin,
            volradius,
            first: ds
                .frames()
                .first()
                .and_then(|f| f.head_pose.as_ref())
                .map(pose_of),
        }
    }

    /// The placement of a package's `template` (the placed template less
    /// the origin) on `ds`: see the module docs.
    pub fn of_package(ds: &Dataset, template: &Mesh, volradius: f64) -> Result<Placement> {
        let first = ds
            .frames()
            .first()
            .and_then(|f| f.head_pose.as_ref())
            .map(pose_of)
            .with_context(|| {
                format!(
                    "dataset {}: its first frame has no head_pose, so the package's place in the capture is unknown (a package records no origin; score its run with `eval --run` instead)",
                    ds.dir().display()
                )
            })?;
        let head = ds.template()?.with_context(|| {
            format!(
                "dataset {}: no template.glb, so the package's place in the capture is unknown",
                ds.dir().display()
            )
        })?;
        if head.positions.len() != template.positions.len() {
            bail!(
                "the package's template has {} vertices, dataset {}'s template.glb {}: the package was not trained on this dataset",
                template.positions.len(),
                ds.dir().display(),
                head.positions.len()
            );
        }
        let placed: Vec<DVec3> = head
            .positions
            .iter()
            .map(|p| first.0 * p.as_dvec3() + first.1)
            .collect();
        let (lo, hi) = placed.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let origin = 0.5 * (lo + hi);
        let worst = placed
            .iter()
            .zip(&template.positions)
            .map(|(p, q)| (*p - origin - q.as_dvec3()).length())
            .fold(0.0, f64::max);
        if worst > TEMPLATE_TOLERANCE_MM {
            bail!(
                "the package's template lies up to {worst:.2} mm from dataset {}'s template.glb placed on its first frame (at most {TEMPLATE_TOLERANCE_MM} mm): the package was not trained on this dataset",
                ds.dir().display()
            );
        }
        Ok(Placement {
            origin,
            volradius,
            first: Some(first),
        })
    }

    /// The model's origin, world mm, as the renderer takes it.
    pub fn origin_f32(&self) -> Vec3 {
        self.origin.as_vec3()
    }

    /// The head pose of a frame whose record has `pose`, in normalised
    /// model units, relative to the first frame; no motion without poses.
    pub fn pose(&self, pose: Option<&HeadPose>) -> Pose {
        let (Some((r0, t0)), Some(p)) = (self.first, pose) else {
            return Pose::IDENTITY;
        };
        let (rf, tf) = pose_of(p);
        let r = rf * r0.transpose();
        let o = self.origin;
        // x' = R (x - t0) + tf about the origin, in model units.
        let t = (r * (o - t0) + tf - o) / self.volradius;
        Pose {
            rotation: r.as_mat3(),
            translation: t.as_vec3(),
        }
    }
}
