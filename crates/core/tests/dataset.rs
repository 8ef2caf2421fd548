//! Dataset v1: writer -> reader round trips, lazy loading and the cache.

mod dataset_support;

use dataset_support::*;
use travatar_core::dataset::{Backgrounds, Dataset, Lighting};

#[test]
fn writer_then_reader_round_trips() {
    let dir = temp_dir("roundtrip");
    let rig = write_small(&dir);
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.rig(), &rig);
    let idx: Vec<u64> = ds.frames().iter().map(|f| f.index).collect();
    assert_eq!(idx, FRAMES);
    assert_eq!(ds.frame(4).unwrap().light, light_for(4, rig.n_lights()));
    assert_eq!(ds.frame(4).unwrap().head_pose.as_ref().unwrap().t[1], 40.0);
    assert!(ds.frame(3).is_none());
    assert_eq!(ds.manifest().backgrounds, Backgrounds::PerFrame);
    assert_eq!(ds.manifest().lighting, Lighting::Varying);
    assert_eq!(ds.manifest().gain_of(&rig.cameras[0].name), 0.5);
    assert_eq!(ds.test_frames().len(), 2);
    assert_eq!(ds.test_frames()[1].light.b, vec![0.3; rig.n_lights()]);
    let b = ds.blendshapes().unwrap();
    assert_eq!(b.names, ["jawOpen", "eyeBlinkLeft"]);
    assert_eq!(b.rows[3], (4, vec![1.0, 0.5]));
    let t = ds.template().unwrap().unwrap();
    assert_eq!(
        t.n_vertices(),
        travatar_core::mesh::procedural::head(6, 8).n_vertices()
    );

    for (ci, cam) in rig.cameras.iter().enumerate() {
        let gain = ds.manifest().gain_of(&cam.name);
        for &f in &FRAMES {
            let img = ds.image(&cam.name, f).unwrap();
            let want = image_for(&rig, ci, f);
            assert_eq!(
                (img.width, img.height, img.channels),
                (want.width, want.height, want.channels)
            );
            // 16-bit quantisation of x * gain, clipped at 1.
            for (a, b) in img.data.iter().zip(&want.data) {
                let b = b.min(1.0 / gain);
                assert!((a - b).abs() <= 0.5 / 65535.0 / gain + 1e-6, "{a} vs {b}");
            }
            let bg = ds.background(&cam.name, f).unwrap();
            assert!((bg.data[0] - image_for(&rig, ci, 100 + f).data[0]).abs() < 1e-4);
        }
        let ti = ds.test_image(&cam.name, 1).unwrap();
        assert!((ti.data[0] - image_for(&rig, ci, 201).data[0]).abs() < 1e-4);
        ds.test_background(&cam.name, 0).unwrap();
    }
    assert!(
        ds.image(&rig.cameras[0].name, 3)
            .unwrap_err()
            .to_string()
            .contains("no frame 3")
    );
    assert!(
        ds.image("nope", 0)
            .unwrap_err()
            .to_string()
            .contains("no camera \"nope\"")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fixed_lighting_exr_without_backgrounds() {
    let dir = temp_dir("fixed");
    let rig = write_fixed_exr(&dir);
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.manifest().lighting, Lighting::Fixed);
    assert_eq!(ds.manifest().backgrounds, Backgrounds::None);
    let img = ds.image(&rig.cameras[2].name, 1).unwrap();
    assert_eq!(img.channels, 1, "monochrome camera");
    let want = image_for(&rig, 2, 1);
    for (a, b) in img.data.iter().zip(&want.data) {
        assert!((a - b).abs() < 1e-3);
    }
    let e = ds
        .background(&rig.cameras[0].name, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no background plates"), "{e}");
    assert!(ds.blendshapes().is_none() && ds.template().unwrap().is_none());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn images_load_lazily_through_a_bounded_cache() {
    let dir = temp_dir("cache");
    let rig = write_small(&dir);
    let one = (6 * 4 * 3 * 4) as usize; // bytes of camera 0's image
    let ds = Dataset::open_with_cache(&dir, 2 * one).unwrap();
    assert_eq!(ds.cache_usage(), (0, 0), "nothing is decoded by open");
    let cam = &rig.cameras[0].name;
    let a = ds.image(cam, 0).unwrap();
    let a2 = ds.image(cam, 0).unwrap();
    assert!(
        std::sync::Arc::ptr_eq(&a, &a2),
        "second load comes from the cache"
    );
    ds.image(cam, 1).unwrap();
    ds.image(cam, 2).unwrap();
    assert_eq!(ds.cache_usage(), (2, 2 * one));
    // Frame 0 was evicted: deleting its file now makes the load fail.
    std::fs::remove_file(dir.join(format!("images/{cam}/000000.png"))).unwrap();
    let e = ds.image(cam, 0).unwrap_err().to_string();
    assert!(e.contains("000000.png"), "{e}");
    assert!(ds.image(cam, 2).is_ok(), "frame 2 is still cached");
    std::fs::remove_dir_all(&dir).unwrap();
}
