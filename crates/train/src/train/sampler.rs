//! Deterministic batches: which (frame, camera) images, which pixels, which
//! noise, all a pure function of the run's seed and the iteration, so a
//! resumed run draws exactly what the uninterrupted one would have.
//!
//! - **Data order.** The `n_frames x n_cameras` training images are visited
//!   in epochs; each epoch is a Fisher-Yates shuffle by ChaCha8 seeded with
//!   the run's seed on stream `2 * epoch + 1`. Image `g = iteration *
//!   batch_size + b` of the run is entry `g mod P` of epoch `g / P`.
//! - **Rays and noise.** Iteration `i` draws from ChaCha8 seeded with the
//!   run's seed on stream `2 * i`: first the seed of the batch's stratified
//!   ray sampling (`crate::render::sample_rays`), then the
//!   reparameterisation noise (`z_dim` standard normals per image,
//!   Box-Muller), then each image's patch position.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One image of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchItem {
    /// Position of the frame in the dataset's frame list.
    pub frame: usize,
    /// Index of the camera in the rig.
    pub camera: usize,
    /// Standard normal noise for `z`, `z_dim` values.
    pub eps: Vec<f32>,
    /// Where the image's patch (VGG / GAN) starts, as fractions of the
    /// free range of its top-left corner, uniform in `[0, 1)^2`.
    pub patch: [f64; 2],
}

/// The draws of one iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// The images.
    pub items: Vec<BatchItem>,
    /// Seed of the ray sampling.
    pub ray_seed: u64,
}

/// The sampler of a run.
#[derive(Clone, Debug)]
pub struct Sampler {
    seed: u64,
    n_frames: usize,
    /// Rig indices of the training cameras.
    cameras: Vec<usize>,
    batch_size: usize,
    z_dim: usize,
    epoch: Option<(u64, Vec<u32>)>,
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

impl Sampler {
    /// A sampler over `n_frames` frames and the training `cameras` (rig
    /// indices).
    pub fn new(
        seed: u64,
        n_frames: usize,
        cameras: Vec<usize>,
        batch_size: usize,
        z_dim: usize,
    ) -> Sampler {
        assert!(n_frames > 0 && !cameras.is_empty() && batch_size > 0);
        Sampler {
            seed,
            n_frames,
            cameras,
            batch_size,
            z_dim,
            epoch: None,
        }
    }

    fn order(&mut self, epoch: u64) -> &[u32] {
        if self.epoch.as_ref().map(|e| e.0) != Some(epoch) {
            let p = (self.n_frames * self.cameras.len()) as u32;
            let mut v: Vec<u32> = (0..p).collect();
            let mut r = rng(self.seed, 2 * epoch + 1);
            for i in (1..v.len()).rev() {
                let j = r.random_range(0..=i);
                v.swap(i, j);
            }
            self.epoch = Some((epoch, v));
        }
        &self.epoch.as_ref().unwrap().1
    }

    /// The batch of iteration `iteration`.
    pub fn batch(&mut self, iteration: u64) -> Batch {
        let p = (self.n_frames * self.cameras.len()) as u64;
        let mut r = rng(self.seed, 2 * iteration);
        let ray_seed = r.random::<u64>();
        let mut items = Vec::with_capacity(self.batch_size);
        for b in 0..self.batch_size as u64 {
            let g = iteration * self.batch_size as u64 + b;
            let e = self.order(g / p)[(g % p) as usize] as usize;
            let (frame, ci) = (e / self.cameras.len(), e % self.cameras.len());
            items.push(BatchItem {
                frame,
                camera: self.cameras[ci],
                eps: Vec::new(),
                patch: [0.0; 2],
            });
        }
        for it in &mut items {
            it.eps = (0..self.z_dim).map(|_| normal(&mut r)).collect();
        }
        for it in &mut items {
            it.patch = [r.random::<f64>(), r.random::<f64>()];
        }
        Batch { items, ray_seed }
    }
}

/// A standard normal sample (Box-Muller).
fn normal(r: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = 1.0 - r.random::<f64>();
    let u2: f64 = r.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_are_a_function_of_seed_and_iteration() {
        let mk = || Sampler::new(3, 5, vec![0, 2], 3, 2);
        let mut a = mk();
        let seq: Vec<_> = (0..10).map(|i| a.batch(i)).collect();
        let mut b = mk();
        assert_eq!(b.batch(7), seq[7]);
        assert_eq!(b.batch(2), seq[2]);
        // An epoch visits every image once.
        let mut c = mk();
        let mut seen: Vec<_> = (0..10)
            .flat_map(|i| c.batch(i).items)
            .take(10)
            .map(|it| (it.frame, it.camera))
            .collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 10);
        assert!(seq.iter().all(|b| b.items.iter().all(|it| it.camera != 1)));
        assert_ne!(seq[0].ray_seed, seq[1].ray_seed);
        let mut d = Sampler::new(4, 5, vec![0, 2], 3, 2);
        assert_ne!(d.batch(0), seq[0]);
    }
}
