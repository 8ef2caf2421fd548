//! The prefetch thread hands the step exactly what preparing the batch on
//! the step's own thread makes (the host inputs are a pure function of the
//! run's seed and the iteration), in order, and names a skipped iteration.

mod common;

use std::sync::Arc;

use common::{make_dataset, tmp};
use glam::Vec3;
use travatar_core::dataset::Dataset;
use travatar_train::data::EncoderInput;
use travatar_train::encoder_crop::EncoderCrop;
use travatar_train::run::RaySampling;
use travatar_train::train::host_batch::{HostBatch, HostSource, Prefetch};
use travatar_train::train::sampler::Sampler;

fn source(ds: &Arc<Dataset>, sampling: RaySampling) -> Arc<HostSource> {
    let names: Vec<String> = ds.rig().cameras.iter().map(|c| c.name.clone()).collect();
    Arc::new(HostSource::new(
        ds.clone(),
        EncoderInput {
            cameras: [names[2].clone(), names[0].clone(), names[4].clone()],
            res: 16,
            crop: EncoderCrop::Centre,
        },
        24,
        4,
        Vec3::new(0.0, 10.0, -5.0),
        sampling,
    ))
}

fn sampler(ds: &Dataset) -> Sampler {
    Sampler::new(
        7,
        ds.frames().len(),
        (0..ds.rig().cameras.len()).collect(),
        2,
        4,
    )
}

fn assert_same(a: &HostBatch, b: &HostBatch) {
    assert_eq!(a.views, b.views);
    assert_eq!(a.rays.rays_per_image, b.rays.rays_per_image);
    assert_eq!(a.rays.pixels, b.rays.pixels);
    assert_eq!(a.rays.target, b.rays.target);
    assert_eq!(a.rays.background, b.rays.background);
    assert_eq!(a.rays.weight, b.rays.weight);
    assert_eq!(a.rays.cameras, b.rays.cameras);
    assert_eq!(a.rays.rays, b.rays.rays);
}

#[test]
fn prefetched_batches_equal_the_ones_made_in_place() {
    let data = make_dataset(&tmp("data-prefetch"), 3, common::N_LIGHTS, false);
    let ds = Arc::new(Dataset::open(&data).unwrap());
    let sampling = RaySampling {
        focus_fraction: 0.8,
        patches_in_l1: true,
    };
    let mut prefetch = Prefetch::start(source(&ds, sampling), sampler(&ds), 3, 9).unwrap();
    let direct = source(&ds, sampling);
    let mut reference = sampler(&ds);
    for it in 3..9 {
        let (batch, host) = prefetch.next(it).unwrap();
        let want_batch = reference.batch(it);
        assert_eq!(batch, want_batch, "iteration {it}");
        let want = direct.prepare(&want_batch).unwrap();
        assert_eq!(host.views.len(), 2 * 3 * 16 * 16);
        assert_eq!(host.rays.rays_per_image, 24 + 4 * 4);
        assert_same(&host, &want);
    }
    let err = prefetch.next(9).unwrap_err().to_string();
    assert!(
        err.contains("iteration 9") && err.contains("stopped"),
        "{err}"
    );
}

#[test]
fn a_skipped_iteration_is_named() {
    let data = make_dataset(&tmp("data-prefetch-skip"), 2, common::N_LIGHTS, false);
    let ds = Arc::new(Dataset::open(&data).unwrap());
    let mut prefetch =
        Prefetch::start(source(&ds, RaySampling::default()), sampler(&ds), 0, 4).unwrap();
    prefetch.next(0).unwrap();
    let err = prefetch.next(2).unwrap_err().to_string();
    assert!(
        err.contains("iteration 2") && err.contains("iteration 1"),
        "{err}"
    );
    // Dropped with batches still queued: the worker ends.
    drop(prefetch);
}

#[test]
fn a_patch_larger_than_the_camera_is_refused_with_the_iteration() {
    let data = make_dataset(&tmp("data-prefetch-patch"), 2, common::N_LIGHTS, false);
    let ds = Arc::new(Dataset::open(&data).unwrap());
    let src = Arc::new(HostSource::new(
        ds.clone(),
        EncoderInput {
            cameras: std::array::from_fn(|i| ds.rig().cameras[i].name.clone()),
            res: 16,
            crop: EncoderCrop::Centre,
        },
        8,
        64,
        Vec3::ZERO,
        RaySampling::default(),
    ));
    let mut prefetch = Prefetch::start(src, sampler(&ds), 0, 2).unwrap();
    let err = format!("{:#}", prefetch.next(0).unwrap_err());
    assert!(
        err.contains("iteration 0") && err.contains("patch side 64"),
        "{err}"
    );
}
