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
//! - **Several views per frame** (`views_per_frame` V > 1, `fit
//!   --views-per-frame`): a step decodes `batch_size` frames and renders
//!   each from V different training cameras, a frame's images consecutive
//!   and sharing its noise. The frames are visited in epochs of their own
//!   (the Fisher-Yates shuffle of the `n_frames` frames, same streams);
//!   iteration `i`'s stream draws the ray seed, then each frame's V cameras
//!   (a partial Fisher-Yates shuffle of the training cameras), then one
//!   noise vector per frame and a patch position per image. With V = 1 the
//!   batches are the ones above, so runs from before the option resume
//!   exactly.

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
    /// Frames decoded per step (each seen by `views` cameras).
    batch_size: usize,
    /// Training cameras per decoded frame.
    views: usize,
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
    /// indices): `batch_size` images a step, one view of each frame.
    pub fn new(
        seed: u64,
        n_frames: usize,
        cameras: Vec<usize>,
        batch_size: usize,
        z_dim: usize,
    ) -> Sampler {
        Sampler::with_views(seed, n_frames, cameras, batch_size, 1, z_dim)
    }

    /// A sampler whose steps decode `batch_size` frames, each seen by
    /// `views` distinct training cameras (`batch_size x views` images).
    ///
    /// # Panics
    /// If a count is 0 or `views` exceeds the cameras (the fit refuses both
    /// first, naming the option).
    pub fn with_views(
        seed: u64,
        n_frames: usize,
        cameras: Vec<usize>,
        batch_size: usize,
        views: usize,
        z_dim: usize,
    ) -> Sampler {
        assert!(n_frames > 0 && !cameras.is_empty() && batch_size > 0);
        assert!(views > 0 && views <= cameras.len());
        Sampler {
            seed,
            n_frames,
            cameras,
            batch_size,
            views,
            z_dim,
            epoch: None,
        }
    }

    /// The entries the epochs shuffle: (frame, camera) pairs with one view
    /// per frame, frames with several.
    fn entries(&self) -> usize {
        if self.views == 1 {
            self.n_frames * self.cameras.len()
        } else {
            self.n_frames
        }
    }

    fn order(&mut self, epoch: u64) -> &[u32] {
        if self.epoch.as_ref().map(|e| e.0) != Some(epoch) {
            let p = self.entries() as u32;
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
        if self.views > 1 {
            return self.multi_view_batch(iteration);
        }
        let p = self.entries() as u64;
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

    /// The batch of iteration `iteration` with several views per frame.
    fn multi_view_batch(&mut self, iteration: u64) -> Batch {
        let p = self.entries() as u64;
        let mut r = rng(self.seed, 2 * iteration);
        let ray_seed = r.random::<u64>();
        let mut items = Vec::with_capacity(self.batch_size * self.views);
        for f in 0..self.batch_size as u64 {
            let g = iteration * self.batch_size as u64 + f;
            let frame = self.order(g / p)[(g % p) as usize] as usize;
            // The first `views` entries of a Fisher-Yates shuffle.
            let mut cams = self.cameras.clone();
            for k in 0..self.views {
                let j = r.random_range(k..cams.len());
                cams.swap(k, j);
                items.push(BatchItem {
                    frame,
                    camera: cams[k],
                    eps: Vec::new(),
                    patch: [0.0; 2],
                });
            }
        }
        for group in items.chunks_mut(self.views) {
            let eps: Vec<f32> = (0..self.z_dim).map(|_| normal(&mut r)).collect();
            for it in group {
                it.eps = eps.clone();
            }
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
        // One view per frame is the plain sampler.
        let mut e = Sampler::with_views(3, 5, vec![0, 2], 3, 1, 2);
        assert_eq!(e.batch(7), seq[7]);
    }

    #[test]
    fn several_views_share_their_frame_and_noise() {
        let cams = vec![0, 2, 3, 5];
        let mk = || Sampler::with_views(9, 4, cams.clone(), 2, 3, 5);
        let mut a = mk();
        let seq: Vec<_> = (0..6).map(|i| a.batch(i)).collect();
        let mut b = mk();
        assert_eq!(b.batch(4), seq[4], "a pure function of seed and iteration");
        for batch in &seq {
            assert_eq!(batch.items.len(), 6);
            for group in batch.items.chunks(3) {
                assert!(group.iter().all(|it| it.frame == group[0].frame));
                assert!(group.iter().all(|it| it.eps == group[0].eps));
                assert_eq!(group[0].eps.len(), 5);
                let mut c: Vec<_> = group.iter().map(|it| it.camera).collect();
                assert!(c.iter().all(|x| cams.contains(x)));
                c.sort();
                c.dedup();
                assert_eq!(c.len(), 3, "a frame's views are distinct cameras");
            }
            assert_ne!(batch.items[0].eps, batch.items[3].eps);
            assert_ne!(batch.items[0].patch, batch.items[1].patch);
        }
        // An epoch visits every frame once: 4 frames in 2 steps of 2.
        let mut frames: Vec<_> = seq[..2]
            .iter()
            .flat_map(|b| b.items.iter().step_by(3).map(|it| it.frame))
            .collect();
        frames.sort();
        assert_eq!(frames, vec![0, 1, 2, 3]);
        // Over the steps every training camera is seen.
        let mut seen: Vec<_> = seq
            .iter()
            .flat_map(|b| &b.items)
            .map(|it| it.camera)
            .collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen, cams);
    }
}
