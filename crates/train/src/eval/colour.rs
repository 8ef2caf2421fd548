//! Colour fidelity: the mean colour of each region of the subject (skin,
//! hair, features) in the render against the ground truth, where the
//! dataset has region maps (`test/regions/`, a synthetic capture's).
//!
//! Per split, the linear recorded values of every colour camera's region
//! pixels are summed over the images, for the render and for the ground
//! truth on the same pixels; the two means become CIE L*a*b* (D65, 1.0 =
//! full scale) and their CIEDE2000 difference is reported. Monochrome
//! cameras hold no colour and are left out.

use std::collections::BTreeMap;

use serde::Serialize;
use travatar_core::dataset::regions::Region;
use travatar_core::metrics::{delta_e_2000, lab_of_linear_rgb};

/// One region's colour in a split.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RegionColour {
    /// The ground truth's mean, CIE L*a*b*.
    pub truth_lab: [f64; 3],
    /// The render's mean on the same pixels, CIE L*a*b*.
    pub render_lab: [f64; 3],
    /// CIEDE2000 of the two.
    pub delta_e_2000: f64,
    /// The ground truth's mean, linear RGB in recorded units.
    pub truth_rgb: [f64; 3],
    /// The render's mean, linear RGB in recorded units.
    pub render_rgb: [f64; 3],
    /// Pixels counted over the split's images.
    pub pixels: u64,
}

/// Sums per region over a split's images.
#[derive(Clone, Debug, Default)]
pub struct ColourAccum {
    sums: BTreeMap<u8, ([f64; 3], [f64; 3], u64)>,
}

impl ColourAccum {
    /// Adds one image: `pred` and `target` (3 floats per pixel) on the
    /// pixels `labels` assigns to a region.
    pub fn add(&mut self, pred: &[f32], target: &[f32], labels: &[u8]) {
        for (p, &l) in labels.iter().enumerate() {
            if l == 0 {
                continue;
            }
            let e = self.sums.entry(l).or_default();
            for c in 0..3 {
                e.0[c] += f64::from(pred[3 * p + c]);
                e.1[c] += f64::from(target[3 * p + c]);
            }
            e.2 += 1;
        }
    }

    /// Each region's means and their difference, by region name; `None`
    /// when no image had a region map.
    pub fn finish(&self) -> Option<BTreeMap<String, RegionColour>> {
        let out: BTreeMap<String, RegionColour> = Region::ALL
            .iter()
            .filter_map(|r| {
                let (pred, target, n) = self.sums.get(&(*r as u8))?;
                let mean = |s: &[f64; 3]| s.map(|v| v / *n as f64);
                let (render_rgb, truth_rgb) = (mean(pred), mean(target));
                let (render_lab, truth_lab) =
                    (lab_of_linear_rgb(render_rgb), lab_of_linear_rgb(truth_rgb));
                Some((
                    r.name().to_string(),
                    RegionColour {
                        delta_e_2000: delta_e_2000(truth_lab, render_lab),
                        truth_lab,
                        render_lab,
                        truth_rgb,
                        render_rgb,
                        pixels: *n,
                    },
                ))
            })
            .collect();
        (!out.is_empty()).then_some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_channel_swap_is_a_large_difference_and_the_truth_none() {
        // Two pixels of skin, one of hair, one unlabelled.
        let target = [
            0.4, 0.2, 0.1, 0.4, 0.2, 0.1, 0.05, 0.03, 0.02, 1.0, 1.0, 1.0,
        ];
        let swapped: Vec<f32> = target.chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        let labels = [1u8, 1, 2, 0];
        let mut same = ColourAccum::default();
        same.add(&target, &target, &labels);
        let same = same.finish().unwrap();
        assert_eq!(same["skin"].pixels, 2);
        assert_eq!(same["hair"].pixels, 1);
        assert!(!same.contains_key("features"));
        assert!(same["skin"].delta_e_2000 < 1e-9);
        let mut sw = ColourAccum::default();
        sw.add(&swapped, &target, &labels);
        let sw = sw.finish().unwrap();
        assert!(sw["skin"].delta_e_2000 > 20.0, "{:?}", sw["skin"]);
        assert!(sw["hair"].delta_e_2000 > 5.0, "{:?}", sw["hair"]);
        assert!(ColourAccum::default().finish().is_none());
    }
}
