//! The paper's literal cell construction: a planar Voronoi diagram of the
//! lights projected into the lat-long image, through a Delaunay triangulation
//! (spade) and its nearest-neighbour queries.

use super::direction::direction_uv;
use crate::{Error, Result};
use glam::DVec3;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// A projected light: its position in the image plane (in radians, so that
/// both axes have the same angular scale) and its rig index.
struct Projected {
    at: Point2<f64>,
    light: u32,
}

impl HasPosition for Projected {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.at
    }
}

fn plane(u: f64, v: f64) -> Point2<f64> {
    let pi = std::f64::consts::PI;
    Point2::new(2.0 * pi * u, pi * v)
}

/// For every pixel centre, the light whose projected position is nearest in
/// the image plane. Lights that project onto the same point as an earlier
/// light lose their cell (reported as empty by the table).
pub(super) fn labels(lights: &[DVec3], width: usize, height: usize) -> Result<Vec<u32>> {
    let mut tri: DelaunayTriangulation<Projected> = DelaunayTriangulation::new();
    for (k, d) in lights.iter().enumerate() {
        let (u, v) = direction_uv(*d);
        let p = Projected {
            at: plane(u, v),
            light: k as u32,
        };
        if tri.locate_vertex(p.at).is_none() {
            tri.insert(p).map_err(|e| {
                Error::invalid(format!(
                    "light {k}: cannot place it in the equirect Voronoi diagram: {e:?}"
                ))
            })?;
        }
    }
    let mut labels = vec![0u32; width * height];
    for j in 0..height {
        for i in 0..width {
            let u = (i as f64 + 0.5) / width as f64;
            let v = (j as f64 + 0.5) / height as f64;
            let near = tri
                .nearest_neighbor(plane(u, v))
                .expect("the triangulation has vertices");
            labels[j * width + i] = near.data().light;
        }
    }
    Ok(labels)
}
