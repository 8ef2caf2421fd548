//! A step's host inputs, made on a worker thread ahead of the step.
//!
//! Everything a step needs from the dataset is host work: the encoder's
//! views of each frame (PNG decoding, cropping), the training images and
//! plates, the sampled rays, their targets and plates, the VGG/GAN patches.
//! [`HostSource::prepare`] makes it from the step's [`Batch`] alone (a pure
//! function of the run's seed and the iteration, so prefetching changes no
//! result), and [`Prefetch`] runs it on its own thread up to [`DEPTH`]
//! iterations ahead, so the device does not wait on PNG decoding. The step
//! then copies to the device only what it uploads anyway: the views, the
//! light and the ray targets and plates (see `objective`).

use std::collections::HashMap;
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Context, Result, bail};
use glam::Vec3;
use travatar_core::dataset::mask::plate_difference_mask;
use travatar_core::dataset::{Backgrounds, Dataset};
use travatar_core::imageio::LinearImage;
use travatar_core::raymarch::pixel_ray;

use super::sampler::{Batch, Sampler};
use crate::data::EncoderInput;
use crate::render::{ImageSample, RayBatch, SampleOptions, sample_rays};
use crate::run::RaySampling;

/// Iterations the prefetch thread may run ahead of the step.
pub const DEPTH: usize = 2;

/// Encoder views kept per frame before the cache is emptied.
const VIEW_CACHE: usize = 4096;

/// One step's host inputs.
#[derive(Debug)]
pub struct HostBatch {
    /// The encoder's three views per decoded frame, `[F, 3, res, res]`
    /// flat (one frame per batch item unless the run renders several views
    /// of each).
    pub views: Vec<f32>,
    /// The sampled rays (and patches), their targets and plates.
    pub rays: RayBatch,
}

/// What the host side of a step reads: the dataset and the run's sampling.
#[derive(Debug)]
pub struct HostSource {
    /// The dataset.
    pub ds: Arc<Dataset>,
    /// Dataset frame index per training frame (the sampler's numbering).
    pub frames: Vec<u64>,
    /// What the motion encoder reads.
    pub encoder: EncoderInput,
    /// Sampled rays per image.
    pub rays: usize,
    /// Side of the VGG/GAN patch per image (0: none).
    pub patch: usize,
    /// The template's origin (mm): rays are made relative to it.
    pub origin: Vec3,
    /// How rays are drawn.
    pub sampling: RaySampling,
    /// Consecutive batch items that are views of one decoded frame.
    pub views_per_frame: usize,
    /// Encoder views per frame.
    views: Mutex<HashMap<u64, Arc<Vec<f32>>>>,
}

impl HostSource {
    /// The host side of a run's steps.
    #[allow(
        clippy::too_many_arguments,
        reason = "one field each, named at the call"
    )]
    pub fn new(
        ds: Arc<Dataset>,
        encoder: EncoderInput,
        rays: usize,
        patch: usize,
        origin: Vec3,
        sampling: RaySampling,
    ) -> HostSource {
        let frames = ds.frames().iter().map(|f| f.index).collect();
        HostSource {
            ds,
            frames,
            encoder,
            rays,
            patch,
            origin,
            sampling,
            views_per_frame: 1,
            views: Mutex::new(HashMap::new()),
        }
    }

    /// The same source for batches whose frames are each seen by
    /// `views_per_frame` consecutive items (the encoder's views once per
    /// frame).
    ///
    /// # Panics
    /// If `views_per_frame` is 0 (run.json and `fit` refuse it first).
    pub fn with_views_per_frame(mut self, views_per_frame: usize) -> HostSource {
        assert!(views_per_frame > 0, "a frame needs at least one view");
        self.views_per_frame = views_per_frame;
        self
    }

    /// The host inputs of `batch`.
    ///
    /// # Errors
    /// When an image cannot be read or a patch does not fit its camera.
    pub fn prepare(&self, batch: &Batch) -> Result<HostBatch> {
        let frames = batch.items.len() / self.views_per_frame;
        let mut views = Vec::with_capacity(frames * 3 * self.encoder.res * self.encoder.res);
        for it in batch.items.iter().step_by(self.views_per_frame) {
            views.extend_from_slice(&self.views(self.frames[it.frame])?);
        }
        let rays = self.rays(batch).context("sampling the batch's rays")?;
        Ok(HostBatch { views, rays })
    }

    /// The encoder's views of dataset frame `frame` (cached).
    fn views(&self, frame: u64) -> Result<Arc<Vec<f32>>> {
        if let Some(v) = self.views.lock().unwrap().get(&frame) {
            return Ok(v.clone());
        }
        let v = Arc::new(self.encoder.views(&self.ds, frame, false)?);
        let mut cache = self.views.lock().unwrap();
        if cache.len() >= VIEW_CACHE {
            cache.clear();
        }
        cache.insert(frame, v.clone());
        Ok(v)
    }

    /// The rays of a batch: stratified, then the patches.
    fn rays(&self, batch: &Batch) -> Result<RayBatch> {
        let ds = &self.ds;
        let mut imgs: Vec<(Arc<LinearImage>, Option<Arc<LinearImage>>)> = Vec::new();
        for it in &batch.items {
            let cam = &ds.rig().cameras[it.camera];
            let f = self.frames[it.frame];
            let img = ds.image(&cam.name, f)?;
            let bg = match ds.manifest().backgrounds {
                Backgrounds::None => None,
                _ => Some(ds.background(&cam.name, f)?),
            };
            imgs.push((img, bg));
        }
        let focus: Vec<Option<Vec<bool>>> = imgs
            .iter()
            .map(|(img, bg)| match bg {
                Some(bg) if self.sampling.focus_fraction > 0.0 => {
                    plate_difference_mask(img, bg).map(Some)
                }
                _ => Ok(None),
            })
            .collect::<travatar_core::Result<_>>()?;
        let samples: Vec<ImageSample> = batch
            .items
            .iter()
            .zip(&imgs)
            .zip(&focus)
            .map(|((it, (img, bg)), focus)| {
                let cam = &ds.rig().cameras[it.camera];
                ImageSample {
                    camera: cam,
                    camera_index: it.camera,
                    image: img,
                    background: bg.as_deref(),
                    gain: ds.manifest().gain_of(&cam.name),
                    focus: focus.as_deref(),
                }
            })
            .collect();
        let mut rb = sample_rays(
            &samples,
            &SampleOptions {
                rays_per_image: self.rays,
                seed: batch.ray_seed,
                jitter: false,
                focus_fraction: self.sampling.focus_fraction,
            },
        )?;
        if self.patch > 0 {
            let p = self.patch;
            let mut target = Vec::new();
            let mut bgv = Vec::new();
            let mut weight = Vec::new();
            let r = self.rays;
            for (b, (it, s)) in batch.items.iter().zip(&samples).enumerate() {
                let (w, h) = (s.camera.width as usize, s.camera.height as usize);
                let (p, x0, y0) = if p <= w && p <= h {
                    let x0 = (it.patch[0] * (w - p + 1) as f64) as usize;
                    let y0 = (it.patch[1] * (h - p + 1) as f64) as usize;
                    (p, x0.min(w - p), y0.min(h - p))
                } else {
                    anyhow::bail!(
                        "patch side {p} does not fit camera {:?} ({w}x{h}); pass a smaller --patch",
                        s.camera.name
                    );
                };
                let old_t = &rb.target[b * r * 3..(b + 1) * r * 3];
                target.extend_from_slice(old_t);
                weight.extend_from_slice(&rb.weight[b * r..(b + 1) * r]);
                weight.extend(std::iter::repeat_n(1.0, p * p));
                if let Some(bg) = &rb.background {
                    bgv.extend_from_slice(&bg[b * r * 3..(b + 1) * r * 3]);
                }
                for j in y0..y0 + p {
                    for i in x0..x0 + p {
                        rb.rays[b].push(pixel_ray(s.camera, i as f64, j as f64));
                        rb.pixels[b].push([i as u32, j as u32]);
                        let px = s.image.pixel(i as u32, j as u32).unwrap();
                        if px.len() == 1 {
                            target.extend_from_slice(&[px[0]; 3]);
                        } else {
                            target.extend_from_slice(&px[..3]);
                        }
                        if let Some(bg) = s.background {
                            let q = bg.pixel(i as u32, j as u32).unwrap();
                            if q.len() == 1 {
                                bgv.extend_from_slice(&[q[0]; 3]);
                            } else {
                                bgv.extend_from_slice(&q[..3]);
                            }
                        }
                    }
                }
            }
            rb.target = target;
            rb.weight = weight;
            if rb.background.is_some() {
                rb.background = Some(bgv);
            }
            rb.rays_per_image = r + p * p;
        }
        for ray in rb.rays.iter_mut().flatten() {
            ray.origin -= self.origin;
        }
        Ok(rb)
    }
}

/// The host inputs of iterations `from..to`, made on a worker thread up to
/// [`DEPTH`] iterations ahead; dropping it stops the thread.
#[derive(Debug)]
pub struct Prefetch {
    rx: Option<Receiver<(u64, Batch, Result<HostBatch>)>>,
    worker: Option<JoinHandle<()>>,
}

impl Prefetch {
    /// Starts the worker on `source` with its own copy of the run's sampler.
    ///
    /// # Errors
    /// When the system refuses a new thread.
    pub fn start(
        source: Arc<HostSource>,
        mut sampler: Sampler,
        from: u64,
        to: u64,
    ) -> Result<Prefetch> {
        let (tx, rx) = sync_channel(DEPTH);
        let worker = std::thread::Builder::new()
            .name("travatar-prefetch".into())
            .spawn(move || {
                for it in from..to {
                    let batch = sampler.batch(it);
                    let host = source.prepare(&batch);
                    if tx.send((it, batch, host)).is_err() {
                        return;
                    }
                }
            })
            .context("starting the batch prefetch thread")?;
        Ok(Prefetch {
            rx: Some(rx),
            worker: Some(worker),
        })
    }

    /// The batch and host inputs of iteration `it` (the iterations are taken
    /// in order, each once).
    ///
    /// # Errors
    /// When preparing them failed (the error names the iteration), or the
    /// worker stopped.
    pub fn next(&mut self, it: u64) -> Result<(Batch, HostBatch)> {
        let rx = self
            .rx
            .as_ref()
            .expect("the prefetch channel is open until drop");
        let Ok((got, batch, host)) = rx.recv() else {
            bail!("iteration {it}: the prefetch thread stopped");
        };
        if got != it {
            bail!("iteration {it}: the prefetch thread made iteration {got}");
        }
        Ok((batch, host.with_context(|| format!("iteration {it}"))?))
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // Closing the channel ends the worker at its next send.
        drop(self.rx.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}
