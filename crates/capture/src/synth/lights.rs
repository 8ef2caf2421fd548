//! The stage's light units as emitters: each is a small source at its rig
//! position, aimed at the stage centre, with an inverse-square falloff and a
//! smooth beam (`cos^2` of the angle off its axis), normalised so that a
//! unit at intensity 1.0 gives irradiance 1.0 at the stage centre on a
//! surface facing it.

use glam::Vec3;
use travatar_core::rig::Rig;

/// The rig's lights in rig order.
#[derive(Clone, Debug)]
pub struct Emitters {
    /// Positions (mm).
    pub position: Vec<Vec3>,
    /// Unit beam axes (towards the stage centre).
    pub axis: Vec<Vec3>,
    /// Distance of each light from the centre (mm), for the normalisation.
    pub radius: Vec<f32>,
}

impl Emitters {
    /// The emitters of a rig.
    pub fn new(rig: &Rig) -> Emitters {
        let position: Vec<Vec3> = rig
            .lights
            .iter()
            .map(|l| {
                Vec3::new(
                    l.position[0] as f32,
                    l.position[1] as f32,
                    l.position[2] as f32,
                )
            })
            .collect();
        Emitters {
            axis: position.iter().map(|p| -p.normalize()).collect(),
            radius: position.iter().map(|p| p.length()).collect(),
            position,
        }
    }

    /// Number of lights.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True without lights.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Irradiance at `x` (normal `n`) from light `i` at intensity 1.0,
    /// ignoring occlusion, and the unit direction to the light. Zero when the
    /// light is behind the surface or the point behind the light.
    #[inline]
    pub fn irradiance(&self, i: usize, x: Vec3, n: Vec3) -> (f32, Vec3) {
        let d = self.position[i] - x;
        let dist2 = d.length_squared();
        let l = d / dist2.sqrt();
        let cos_n = n.dot(l);
        let cos_beam = -l.dot(self.axis[i]);
        if cos_n <= 0.0 || cos_beam <= 0.0 {
            return (0.0, l);
        }
        let r2 = self.radius[i] * self.radius[i];
        (cos_n * cos_beam * cos_beam * r2 / dist2, l)
    }
}
