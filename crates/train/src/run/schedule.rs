//! The learning-rate schedule of a run (`run.json`'s `lr_schedule`).
//!
//! A new run decays cosine-wise from its learning rate to a tenth of it over
//! the iterations its first `fit` asked for, then holds that tenth (a
//! resume that goes further keeps it); the schedule is a function of the
//! iteration alone, so a resumed run follows it exactly. Runs written before
//! schedules existed have none in `run.json` and keep a constant rate.

use serde::{Deserialize, Serialize};

/// The fraction of the learning rate a cosine schedule ends at.
pub const COSINE_FINAL_FRACTION: f64 = 0.1;

/// The schedule a new run asks for (`fit --lr-schedule`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ScheduleKind {
    /// The configured rate throughout (runs before schedules existed).
    Constant,
    /// Cosine from the rate to a tenth of it over `--iters`.
    #[default]
    Cosine,
}

/// How the learning rate changes over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    /// The configured rate throughout.
    #[default]
    Constant,
    /// `lr (f + (1 - f) (1 + cos(pi t / T)) / 2)` for iteration `t < T`,
    /// then `f lr`.
    Cosine {
        /// `T`: the iterations the decay spans.
        iterations: u64,
        /// `f`: the fraction of the rate it ends at.
        final_fraction: f64,
    },
}

impl LrSchedule {
    /// The cosine schedule over `iterations` to [`COSINE_FINAL_FRACTION`].
    pub fn cosine(iterations: u64) -> LrSchedule {
        LrSchedule::Cosine {
            iterations,
            final_fraction: COSINE_FINAL_FRACTION,
        }
    }

    /// The learning rate at iteration `it` of a run whose rate is `lr`.
    pub fn lr(&self, lr: f64, it: u64) -> f64 {
        match *self {
            LrSchedule::Constant => lr,
            LrSchedule::Cosine {
                iterations,
                final_fraction: f,
            } => {
                if it >= iterations || iterations == 0 {
                    f * lr
                } else {
                    let c = (std::f64::consts::PI * it as f64 / iterations as f64).cos();
                    lr * (f + (1.0 - f) * 0.5 * (1.0 + c))
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cosine_falls_from_lr_to_a_tenth_and_stays() {
        let s = LrSchedule::cosine(100);
        assert_eq!(s.lr(1e-3, 0), 1e-3);
        assert!((s.lr(1e-3, 50) - 0.55e-3).abs() < 1e-12);
        assert!((s.lr(1e-3, 100) - 1e-4).abs() < 1e-12);
        assert!((s.lr(1e-3, 5000) - 1e-4).abs() < 1e-12);
        assert!(s.lr(1e-3, 30) > s.lr(1e-3, 31));
        assert_eq!(LrSchedule::Constant.lr(1e-3, 77), 1e-3);
    }

    #[test]
    fn a_run_json_without_a_schedule_is_constant_and_the_schedule_round_trips() {
        let s = LrSchedule::cosine(8000);
        let j = serde_json::to_string(&s).unwrap();
        assert_eq!(
            j,
            r#"{"kind":"cosine","iterations":8000,"final_fraction":0.1}"#
        );
        assert_eq!(serde_json::from_str::<LrSchedule>(&j).unwrap(), s);
        assert_eq!(LrSchedule::default(), LrSchedule::Constant);
    }
}
