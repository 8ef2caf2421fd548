//! How long `Dataset::open` takes on a capture of the paper's size: 10,000
//! frames x 24 cameras (356 lights), with small images (copies of one valid
//! 16-bit PNG, so the test measures validation, not decoding).
//!
//! Ignored by default (it makes 240,000 directory entries); run it with
//! `cargo test -p travatar-core --test dataset_scale -- --ignored --nocapture`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;
use travatar_core::dataset::{
    Backgrounds, DATASET_VERSION, Dataset, FrameRecord, Lighting, Manifest, Provenance,
};
use travatar_core::imageio::{ImageFormat, LinearImage, write_png16};
use travatar_core::rig::Rig;

const FRAMES: u64 = 10_000;

#[test]
#[ignore]
fn opens_a_10000_frame_24_camera_capture_in_seconds() {
    let dir = std::env::temp_dir().join(format!("travatar-ds-scale-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let assets =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/rigs/lightstage-356.json");
    let mut rig = Rig::load(&assets).unwrap();
    for c in &mut rig.cameras {
        c.width = 8;
        c.height = 8;
        c.mono = false;
    }
    std::fs::create_dir_all(&dir).unwrap();
    rig.save(&dir.join("rig.json")).unwrap();
    let n = rig.n_lights();
    let mut text = String::new();
    for i in 0..FRAMES {
        let mut light = vec![0.05f32; n];
        light[(i as usize * 7) % n] = 1.0;
        let r = FrameRecord {
            index: i,
            time: i as f64 / 20.0,
            segment: format!("seg{}", i / 1000),
            light,
            head_pose: None,
        };
        text.push_str(&serde_json::to_string(&r).unwrap());
        text.push('\n');
    }
    std::fs::write(dir.join("frames.jsonl"), text).unwrap();
    let manifest = Manifest {
        version: DATASET_VERSION,
        image_format: ImageFormat::Png16,
        gain: rig
            .cameras
            .iter()
            .map(|c| (c.name.clone(), 1.0))
            .collect::<BTreeMap<_, _>>(),
        lighting: Lighting::Varying,
        backgrounds: Backgrounds::None,
        frames: FRAMES as usize,
        test_frames: 0,
        template: None,
        blendshapes: None,
        split: None,
        provenance: Provenance {
            source: "scale-test".into(),
            origin: None,
            created_by: "dataset_scale.rs".into(),
            notes: vec![],
        },
    };
    std::fs::write(
        dir.join("dataset.json"),
        serde_json::to_string_pretty(&manifest).unwrap(),
    )
    .unwrap();
    let proto = dir.join("proto.png");
    write_png16(&proto, &LinearImage::filled(8, 8, 3, 0.25).unwrap(), 1.0).unwrap();
    let bytes = std::fs::read(&proto).unwrap();
    let t = Instant::now();
    for c in &rig.cameras {
        let d = dir.join("images").join(&c.name);
        std::fs::create_dir_all(&d).unwrap();
        for i in 0..FRAMES {
            std::fs::write(d.join(format!("{i:06}.png")), &bytes).unwrap();
        }
    }
    eprintln!("made {} image entries in {:.1?}", FRAMES * 24, t.elapsed());

    let t = Instant::now();
    let ds = Dataset::open(&dir).unwrap();
    let took = t.elapsed();
    eprintln!(
        "Dataset::open: {} frames x {} cameras x {} lights in {took:.2?}",
        ds.frames().len(),
        ds.rig().cameras.len(),
        ds.rig().n_lights()
    );
    assert!(took.as_secs_f64() < 30.0, "open took {took:.1?}");
    assert_eq!(
        ds.image(&rig.cameras[5].name, 9_999).unwrap().data[0],
        16384.0 / 65535.0
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
