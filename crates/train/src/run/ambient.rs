//! The fade of the appearance decoder's ambient term (`run.json`'s
//! `ambient_fade`).
//!
//! The decoder's `A mean(l)` term ([`crate::model::appearance`]) starts the
//! avatar lit with the capture's brightness, but it answers every light
//! vector of the same total alike, wherever its lights are: an ambient
//! shortcut. A capture lit by group patterns over a uniform base light
//! (the synthetic stage: 71 % of every frame's light is the base) is
//! explained mostly by it, and the avatar then relights flat: under the
//! studio map, whose light comes from a few softboxes, the demo avatar
//! showed the average training frame's brightness where the subject is
//! dark (relight foreground MAE 13 under studio against 4-5 under the
//! other maps). A new run multiplies the term by a weight that is 1 until
//! `from`, falls linearly to 0 at `to` and stays 0, so that the light
//! branch, one response per light, explains the capture by the end. The
//! weight is a function of the iteration alone: a resume, eval and export
//! of a checkpoint use the weight of its iteration.

use serde::{Deserialize, Serialize};

/// The ambient term's weight over a run: 1, then linear to 0 over
/// `from..to`, then 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmbientFade {
    /// The iteration the fade starts at.
    pub from: u64,
    /// The iteration the term is gone at (`> from`).
    pub to: u64,
}

impl AmbientFade {
    /// The weight at iteration `it`.
    pub fn weight(&self, it: u64) -> f32 {
        if it <= self.from {
            1.0
        } else if it >= self.to {
            0.0
        } else {
            1.0 - (it - self.from) as f32 / (self.to - self.from) as f32
        }
    }

    /// The weight at `it` of a run with `fade` (runs without one keep the
    /// term: 1).
    pub fn weight_of(fade: Option<&AmbientFade>, it: u64) -> f32 {
        fade.map_or(1.0, |f| f.weight(it))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weight_holds_falls_and_stays_gone() {
        let f = AmbientFade { from: 100, to: 300 };
        assert_eq!(f.weight(0), 1.0);
        assert_eq!(f.weight(100), 1.0);
        assert_eq!(f.weight(200), 0.5);
        assert_eq!(f.weight(300), 0.0);
        assert_eq!(f.weight(10_000), 0.0);
        assert_eq!(AmbientFade::weight_of(None, 10_000), 1.0);
    }
}
