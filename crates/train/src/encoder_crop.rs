//! Where the motion encoder's views are cut from its cameras' images
//! (issue 15, item 10): the image's centred square, as in runs before the
//! choice, or a square around the head, so that the face covers more of the
//! view's pixels. The head's square is fixed per camera when the run starts
//! (the projection of the placed template's head, [`head_points`], grown by
//! [`HEAD_MARGIN`] for the head's motion) and is the same for every frame:
//! the encoder sees the head move inside it, as it must to find the head's
//! pose.

use anyhow::{Result, bail};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use travatar_core::mesh::Mesh;
use travatar_core::rig::Camera;

/// The margin added on every side of the template's projected box, as a
/// share of the box's larger side: the head turns and moves during a
/// performance, and the first frame's template is where it starts.
pub const HEAD_MARGIN: f64 = 0.1;

/// A square of an image, in pixels (top-left corner and side).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CropBox {
    /// Left column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Side.
    pub side: u32,
}

impl CropBox {
    /// The centred square of a `width x height` image, as large as it fits.
    pub fn centred(width: u32, height: u32) -> CropBox {
        let side = width.min(height);
        CropBox {
            x0: (width - side) / 2,
            y0: (height - side) / 2,
            side,
        }
    }

    /// Whether the box is not empty and lies inside a `width x height` image.
    pub fn fits(&self, width: u32, height: u32) -> bool {
        self.side > 0
            && u64::from(self.x0) + u64::from(self.side) <= u64::from(width)
            && u64::from(self.y0) + u64::from(self.side) <= u64::from(height)
    }
}

/// The crop `fit --encoder-crop` asks of a new run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CropKind {
    /// The image's centred square.
    Centre,
    /// A square around the head, per encoder camera.
    Head,
}

impl CropKind {
    /// The name `fit --encoder-crop` and run.json spell.
    pub fn name(self) -> &'static str {
        match self {
            CropKind::Centre => "centre",
            CropKind::Head => "head",
        }
    }
}

/// A run's crop of its three encoder views (run.json's `encoder_crop`;
/// absent in runs written before the choice: the centred square).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EncoderCrop {
    /// Each image's centred square.
    #[default]
    Centre,
    /// A fixed square per encoder camera (front, left, right), around the
    /// head ([`head_boxes`]).
    Head {
        /// The squares, in the encoder cameras' order.
        boxes: [CropBox; 3],
    },
}

impl EncoderCrop {
    /// The crop of a new run: `cams` are the encoder cameras and `head`
    /// the placed template's vertices (world mm) for [`CropKind::Head`].
    ///
    /// # Errors
    /// As [`head_boxes`].
    pub fn new(kind: CropKind, cams: [&Camera; 3], head: &[DVec3]) -> Result<EncoderCrop> {
        Ok(match kind {
            CropKind::Centre => EncoderCrop::Centre,
            CropKind::Head => EncoderCrop::Head {
                boxes: head_boxes(cams, head)?,
            },
        })
    }

    /// The kind of crop.
    pub fn kind(&self) -> CropKind {
        match self {
            EncoderCrop::Centre => CropKind::Centre,
            EncoderCrop::Head { .. } => CropKind::Head,
        }
    }

    /// The square of encoder view `view` (0 front, 1 left, 2 right) in its
    /// camera's `width x height` image (not checked against it: see
    /// [`CropBox::fits`]).
    pub fn box_of(&self, view: usize, width: u32, height: u32) -> CropBox {
        match self {
            EncoderCrop::Centre => CropBox::centred(width, height),
            EncoderCrop::Head { boxes } => boxes[view],
        }
    }
}

/// The vertices of `mesh` (world mm) that the head crop frames. With a face
/// weight, those at or above the face's lowest point (weight at least 0.5)
/// along `up`, the template's up axis in the world: a bust's neck and
/// shoulders do not widen the crop. Without one, every vertex.
pub fn head_points(mesh: &Mesh, up: DVec3) -> Vec<DVec3> {
    let world = mesh.positions.iter().map(|p| p.as_dvec3());
    let chin = mesh.face_weight.as_ref().and_then(|w| {
        world
            .clone()
            .zip(w)
            .filter(|(_, w)| **w >= 0.5)
            .map(|(p, _)| p.dot(up))
            .min_by(f64::total_cmp)
    });
    match chin {
        Some(chin) => world.filter(|p| p.dot(up) >= chin).collect(),
        None => world.collect(),
    }
}

/// Per camera, the square around the projection of `points` (world mm):
/// their bounding box grown by [`HEAD_MARGIN`] of its larger side on every
/// side, squared about its centre, at most the image's shorter side and
/// moved inside the image.
///
/// # Errors
/// When no point projects to a finite pixel in front of a camera.
pub fn head_boxes(cams: [&Camera; 3], points: &[DVec3]) -> Result<[CropBox; 3]> {
    let mut out = [CropBox {
        x0: 0,
        y0: 0,
        side: 0,
    }; 3];
    for (slot, cam) in out.iter_mut().zip(cams) {
        let (mut lo, mut hi) = (glam::DVec2::INFINITY, glam::DVec2::NEG_INFINITY);
        for p in points {
            if let Some(px) = cam.project(*p).filter(|px| px.is_finite()) {
                lo = lo.min(px);
                hi = hi.max(px);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            bail!(
                "camera {}: the head's template does not project into it, so no head crop can be cut for the motion encoder (use --encoder-crop centre)",
                cam.name
            );
        }
        let extent = (hi - lo).max_element();
        let limit = cam.width.min(cam.height);
        let side = ((extent * (1.0 + 2.0 * HEAD_MARGIN)).ceil() as u32).clamp(1, limit);
        let centre = (lo + hi) / 2.0;
        // Pixel i spans [i - 0.5, i + 0.5] (Camera::project).
        let corner = |c: f64, size: u32| -> u32 {
            let start = (c + 0.5 - f64::from(side) / 2.0).round();
            start.clamp(0.0, f64::from(size - side)) as u32
        };
        *slot = CropBox {
            x0: corner(centre.x, cam.width),
            y0: corner(centre.y, cam.height),
            side,
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use travatar_core::rig::Rig;
    use travatar_core::rig::stage::lightstage;

    fn cams(rig: &Rig) -> [&Camera; 3] {
        [&rig.cameras[0], &rig.cameras[1], &rig.cameras[2]]
    }

    /// A face-sized cloud at the rig's centre (the stage frames a whole head tightly).
    fn head() -> Vec<DVec3> {
        let mut pts = Vec::new();
        for i in -2..=2 {
            for j in -2..=2 {
                for k in -2..=2 {
                    pts.push(DVec3::new(
                        i as f64 * 20.0,
                        j as f64 * 27.0,
                        k as f64 * 22.0,
                    ));
                }
            }
        }
        pts
    }

    #[test]
    fn centred_is_the_shorter_side_in_the_middle() {
        assert_eq!(
            CropBox::centred(320, 240),
            CropBox {
                x0: 40,
                y0: 0,
                side: 240
            }
        );
        assert!(CropBox::centred(320, 240).fits(320, 240));
        assert!(!CropBox::centred(320, 240).fits(260, 240));
    }

    #[test]
    fn head_boxes_hold_every_point_with_the_margin() {
        let rig = lightstage();
        let pts = head();
        let boxes = head_boxes(cams(&rig), &pts).unwrap();
        for (b, c) in boxes.iter().zip(cams(&rig)) {
            assert!(b.fits(c.width, c.height), "{b:?} in {}", c.name);
            assert!(
                b.side < c.width.min(c.height),
                "the head is smaller than the image"
            );
            let px: Vec<_> = pts.iter().filter_map(|p| c.project(*p)).collect();
            let extent = px.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                (lo.min(p.x.min(p.y)), hi.max(p.x.max(p.y)))
            });
            assert!(extent.0 < extent.1);
            for p in &px {
                let (x, y) = (p.x - f64::from(b.x0), p.y - f64::from(b.y0));
                let m = f64::from(b.side) * HEAD_MARGIN / (1.0 + 2.0 * HEAD_MARGIN) - 1.0;
                assert!(x >= m && y >= m, "{p:?} in {b:?}");
                assert!(x <= f64::from(b.side) - m && y <= f64::from(b.side) - m);
            }
        }
    }

    #[test]
    fn a_head_larger_than_the_image_gets_the_shorter_side() {
        let rig = lightstage();
        let big: Vec<DVec3> = head().into_iter().map(|p| p * 20.0).collect();
        let boxes = head_boxes(cams(&rig), &big).unwrap();
        for (b, c) in boxes.iter().zip(cams(&rig)) {
            assert_eq!(b.side, c.width.min(c.height));
            assert!(b.fits(c.width, c.height));
        }
    }

    #[test]
    fn a_head_behind_the_camera_is_refused_by_name() {
        let rig = lightstage();
        let c = &rig.cameras[0];
        let behind = vec![c.centre() - c.forward().normalize() * 100.0];
        let e = head_boxes(cams(&rig), &behind).unwrap_err().to_string();
        assert!(e.contains(&c.name), "{e}");
    }

    #[test]
    fn head_points_leave_out_what_is_below_the_chin() {
        let positions = vec![
            glam::Vec3::new(0.0, 100.0, 0.0),
            glam::Vec3::new(0.0, -100.0, 50.0),
            glam::Vec3::new(0.0, -200.0, 0.0),
            glam::Vec3::new(10.0, 0.0, 50.0),
        ];
        let uvs = vec![glam::Vec2::ZERO; 4];
        let mut mesh = Mesh::new(positions, uvs, vec![[0, 1, 2], [0, 2, 3]]).unwrap();
        assert_eq!(head_points(&mesh, DVec3::Y).len(), 4, "no face weight: all");
        mesh.face_weight = Some(vec![0.0, 1.0, 0.0, 0.9]);
        let pts = head_points(&mesh, DVec3::Y);
        assert_eq!(pts.len(), 3);
        assert!(
            pts.iter().all(|p| p.y >= -100.0),
            "the neck's vertex is out"
        );
        // Upside down, the chin is the other way: the crown's vertex is out.
        let flipped = head_points(&mesh, -DVec3::Y);
        assert_eq!(flipped.len(), 3, "{flipped:?}");
        assert!(flipped.iter().all(|p| p.y <= 0.0), "{flipped:?}");
    }

    #[test]
    fn run_json_spells_the_crop() {
        let head = EncoderCrop::Head {
            boxes: [CropBox {
                x0: 1,
                y0: 2,
                side: 3,
            }; 3],
        };
        let s = serde_json::to_string(&head).unwrap();
        assert!(s.contains("\"kind\":\"head\""), "{s}");
        assert_eq!(serde_json::from_str::<EncoderCrop>(&s).unwrap(), head);
        assert_eq!(
            serde_json::from_str::<EncoderCrop>("{\"kind\":\"centre\"}").unwrap(),
            EncoderCrop::Centre
        );
        assert_eq!(head.box_of(2, 10, 10).side, 3);
        assert_eq!(
            EncoderCrop::Centre.box_of(0, 10, 6),
            CropBox::centred(10, 6)
        );
    }
}
