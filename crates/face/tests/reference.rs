//! The Rust tracker against `scripts/face_reference.py` (the same pipeline
//! in Python over ONNX Runtime, `tests/data/face/reference.json`) on the
//! same images: detections, the landmark regions, the landmarks of both the
//! detection's region and the tracking region, the eye model's openings on
//! the crops the tracking landmarks give; then the tracker as a whole on
//! them, and on frames with no face.

use glam::{Vec2, Vec3};
use serde_json::Value;
use std::path::{Path, PathBuf};
use travatar_face::tracker::{roi_of_detection, roi_of_landmarks};
use travatar_face::{FacePick, Frame, NoFace, Roi, Tracker, TrackerOptions, eyes};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/face")
}

fn reference() -> Value {
    let text = std::fs::read_to_string(data().join("reference.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn tracker(test: &str) -> Option<Tracker> {
    let env = travatar_face::FaceModels::shipped()
        .map(|_| ())
        .map_err(|e| e.to_string());
    travatar_ort_testing::require(test, env)?;
    Some(Tracker::new(
        travatar_face::FaceModels::shipped().unwrap(),
        TrackerOptions::default(),
    ))
}

fn v2(v: &Value) -> Vec2 {
    Vec2::new(v[0].as_f64().unwrap() as f32, v[1].as_f64().unwrap() as f32)
}

fn roi(v: &Value) -> Roi {
    Roi {
        centre: v2(&v["centre"]),
        side: v["side"].as_f64().unwrap() as f32,
        rotation: v["rotation"].as_f64().unwrap() as f32,
    }
}

fn landmarks(v: &Value) -> Vec<Vec3> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let c = |i: usize| p[i].as_f64().unwrap() as f32;
            Vec3::new(c(0), c(1), c(2))
        })
        .collect()
}

/// Largest distance between matching landmarks (x, y and z).
fn farthest(a: &[Vec3], b: &[Vec3]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, f32::max)
}

fn assert_roi(what: &str, got: &Roi, want: &Roi) {
    let d = (got.centre - want.centre).length();
    assert!(
        d < 0.02
            && (got.side - want.side).abs() < 0.02
            && (got.rotation - want.rotation).abs() < 1e-3,
        "{what}: {got:?}, the reference {want:?}"
    );
}

#[test]
fn the_pipeline_matches_the_reference_script() {
    let Some(mut t) = tracker("the_pipeline_matches_the_reference_script") else {
        return;
    };
    let r = reference();
    for (name, want) in r["images"].as_object().unwrap() {
        let frame = Frame::open(&data().join(name)).unwrap();
        let faces = t.detect(&frame).unwrap();
        let expect = want["detections"].as_array().unwrap();
        assert_eq!(faces.len(), expect.len(), "{name}: detections");
        for (d, e) in faces.iter().zip(expect) {
            let kp = e["keypoints"].as_array().unwrap();
            let worst = d
                .keypoints
                .iter()
                .zip(kp)
                .map(|(k, w)| (*k - v2(w)).length())
                .fold((d.centre - v2(&e["centre"])).length(), f32::max);
            assert!(worst < 0.05, "{name}: detection {d:?} against {e}");
            assert!((d.score - e["score"].as_f64().unwrap() as f32).abs() < 1e-4);
        }
        let face = &want["face"];
        if face.is_null() {
            continue;
        }
        let d = FacePick::Largest.pick(&faces).unwrap();
        let region = roi_of_detection(d, 1.5);
        assert_roi(name, &region, &roi(&face["roi"]));
        let (points, presence) = t.landmarks(&frame, &region).unwrap();
        let far = farthest(&points, &landmarks(&face["landmarks"]));
        eprintln!("{name}: landmarks within {far:.4} px of the reference's, presence {presence}");
        assert!(far < 0.05, "{name}: landmarks {far} px off");
        assert!(presence > 0.99);
        // The next frame's region from these landmarks, and its landmarks.
        let next = roi_of_landmarks(&points, 1.5);
        assert_roi(
            &format!("{name} tracking"),
            &next,
            &roi(&face["tracking_roi"]),
        );
        let (points, _) = t.landmarks(&frame, &next).unwrap();
        let far = farthest(&points, &landmarks(&face["tracking_landmarks"]));
        assert!(far < 0.05, "{name}: tracking landmarks {far} px off");
        // The eye model on the crops those landmarks give.
        for (key, eye) in [("right_eye", eyes::RIGHT), ("left_eye", eyes::LEFT)] {
            let want = &face["tracking_eyes"][key];
            let ring: Vec<usize> = want["ring"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as usize)
                .collect();
            assert_eq!(ring, eye.ring, "{name} {key}: ring");
            assert_roi(
                &format!("{name} {key}"),
                &eyes::eye_roi(&points, &eye),
                &roi(&want["roi"]),
            );
            let opening = t.eye(&frame, &points, &eye).unwrap().expect("a crop");
            let far = opening
                .iter()
                .zip(want["opening"].as_array().unwrap())
                .map(|(p, w)| (*p - v2(w)).length())
                .fold(0.0, f32::max);
            eprintln!("{name} {key}: opening within {far:.4} px of the reference's");
            assert!(far < 0.05, "{name} {key}: opening {far} px off");
        }
    }
}

#[test]
fn the_tracker_follows_a_turned_face_and_says_why_there_is_none() {
    let Some(mut t) = tracker("the_tracker_follows_a_turned_face") else {
        return;
    };
    t.options.smoothing = None;
    t.options.calibration_frames = 3;
    let open = |n: &str| Frame::open(&data().join(n)).unwrap();
    let (upright, turned) = (open("astronaut.png"), open("astronaut_turned.png"));
    let a = t.track(&upright, 0.0).unwrap().unwrap();
    assert!(a.detected && !a.calibrated);
    // The same frame again: tracked from the landmarks, no detection; once
    // the neutral face is calibrated (on it), every weight stays under 0.1
    // (the landmarks move a little with the region they are cropped from:
    // 0.057 measured, BrowDownRight).
    let mut b = a.clone();
    for k in 1..6 {
        b = t.track(&upright, k as f64 / 30.0).unwrap().unwrap();
        assert!(!b.detected);
    }
    assert!(b.calibrated);
    let most = b.weights.iter().fold(0.0f32, |m, w| m.max(*w));
    eprintln!("the neutral face against itself: largest weight {most}");
    assert!(most < 0.1, "{:?}", b.weights);
    // Turned 25 degrees anticlockwise on screen: roll by 25 degrees (the
    // face's own roll seen from the camera: its left side drops).
    t.reset();
    let c = t.track(&turned, 0.0).unwrap().unwrap();
    let roll = (c.pose.angles[2] - a.pose.angles[2]).to_degrees();
    eprintln!(
        "upright {:?}, turned {:?}: roll {roll:.2} degrees",
        a.pose.angles, c.pose.angles
    );
    assert!((roll.abs() - 25.0).abs() < 1.5, "roll {roll}");
    assert_eq!(c.descriptor().len(), 468 * 3);

    // No face: a black frame, a white one, one of noise.
    t.reset();
    let black = open("black.png");
    assert_eq!(t.track(&black, 0.0).unwrap(), Err(NoFace::Dark));
    let white = Frame::new(64, 48, vec![255; 64 * 48 * 3]).unwrap();
    assert_eq!(t.track(&white, 0.0).unwrap(), Err(NoFace::Overexposed));
    let mut s = 12345u32;
    let noise: Vec<u8> = (0..128 * 96 * 3)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 24) as u8
        })
        .collect();
    let noise = Frame::new(128, 96, noise).unwrap();
    assert!(matches!(
        t.track(&noise, 0.0).unwrap(),
        Err(NoFace::NotFound | NoFace::NotConfirmed)
    ));
    // A lost face is found again.
    assert!(t.track(&upright, 0.1).unwrap().is_ok());
}

#[test]
fn of_two_faces_the_largest_is_tracked_unless_another_is_picked() {
    let Some(mut t) = tracker("of_two_faces_the_largest_is_tracked") else {
        return;
    };
    let two = Frame::open(&data().join("two_faces.png")).unwrap();
    let faces = t.detect(&two).unwrap();
    assert_eq!(faces.len(), 2);
    let big = t.track(&two, 0.0).unwrap().unwrap();
    assert!(big.roi.centre.x < 256.0, "{:?}", big.roi);
    t.reset();
    t.options.pick = FacePick::Nearest(Vec2::new(400.0, 128.0));
    let small = t.track(&two, 0.0).unwrap().unwrap();
    assert!(small.roi.centre.x > 256.0, "{:?}", small.roi);
    // Or follow a detection by hand.
    t.reset();
    let left = faces.iter().find(|d| d.centre.x < 256.0).unwrap();
    t.follow(left);
    let f = t.track(&two, 0.0).unwrap().unwrap();
    assert!(!f.detected && f.roi.centre.x < 256.0);
}

#[test]
fn unreadable_frames_are_named() {
    let dir = std::env::temp_dir().join(format!("travatar-face-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("broken.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let e = Frame::open(&bad).unwrap_err().to_string();
    assert!(e.contains("broken.png"), "{e}");
    let e = Frame::open(&dir.join("missing.png"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.png"), "{e}");
    let mut source = travatar_face::FrameSource::images(&dir, 30.0).unwrap();
    let e = source.next_frame().map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("broken.png"), "{e}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = travatar_face::FrameSource::images(&empty, 30.0)
        .map(|_| ())
        .unwrap_err();
    assert!(e.to_string().contains("no .png"), "{e}");
    let e = travatar_face::FrameSource::video(&dir.join("clip.mp4"))
        .map(|_| ())
        .unwrap_err();
    assert!(e.to_string().contains("clip.mp4"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `frame` with the opening of `eye` (the reference's points) painted over
/// in the skin colour from below it: the eye shut.
fn paint_shut(frame: &Frame, opening: &[Vec2]) -> Frame {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let mut rgb = frame.rgb().to_vec();
    let lo = opening.iter().fold(Vec2::splat(f32::MAX), |m, p| m.min(*p));
    let hi = opening.iter().fold(Vec2::splat(f32::MIN), |m, p| m.max(*p));
    // Skin: the pixel an eye's height below the opening.
    let at = |x: usize, y: usize| (y * w + x) * 3;
    let below = at(
        ((lo.x + hi.x) * 0.5) as usize,
        (hi.y + (hi.y - lo.y)) as usize,
    );
    let skin = [rgb[below], rgb[below + 1], rgb[below + 2]];
    // The ring runs along the lower lid, then back along the upper.
    let polygon: Vec<Vec2> = opening[..9]
        .iter()
        .chain(opening[9..].iter().rev())
        .copied()
        .collect();
    let inside = |p: Vec2| {
        let mut odd = false;
        for k in 0..polygon.len() {
            let (a, b) = (polygon[k], polygon[(k + 1) % polygon.len()]);
            if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
                odd = !odd;
            }
        }
        odd
    };
    for y in (lo.y as usize).saturating_sub(1)..(hi.y as usize + 2).min(h) {
        for x in (lo.x as usize).saturating_sub(1)..(hi.x as usize + 2).min(w) {
            // Grown by a pixel: the lash line goes too.
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let near = [Vec2::ZERO, Vec2::X, -Vec2::X, Vec2::Y, -Vec2::Y];
            if near.iter().any(|d| inside(p + *d)) {
                rgb[at(x, y)..at(x, y) + 3].copy_from_slice(&skin);
            }
        }
    }
    Frame::new(frame.width(), frame.height(), rgb).unwrap()
}

#[test]
fn an_eye_painted_shut_reads_as_that_eyes_blink() {
    let Some(mut t) = tracker("an_eye_painted_shut_reads_as_that_eyes_blink") else {
        return;
    };
    t.options.smoothing = None;
    t.options.calibration_frames = 3;
    let r = reference();
    // The larger face of two_faces.png: the photo at full resolution.
    let face = &r["images"]["two_faces.png"]["face"];
    let opening = |key: &str| -> Vec<Vec2> {
        face["tracking_eyes"][key]["opening"]
            .as_array()
            .unwrap()
            .iter()
            .map(v2)
            .collect()
    };
    let upright = Frame::open(&data().join("two_faces.png")).unwrap();
    let weight = |f: &travatar_face::TrackedFace, n: &str| {
        f.weights[travatar_core::drive::arkit::index(n).unwrap()]
    };
    for k in 0..4 {
        let f = t.track(&upright, k as f64 / 30.0).unwrap().unwrap();
        assert!(weight(&f, "EyeBlinkRight") < 0.1 && weight(&f, "EyeBlinkLeft") < 0.1);
    }
    // The subject's right eye (image left) shut: its blink, not the other's.
    let right_shut = paint_shut(&upright, &opening("right_eye"));
    let f = t.track(&right_shut, 0.2).unwrap().unwrap();
    let (r_, l_) = (weight(&f, "EyeBlinkRight"), weight(&f, "EyeBlinkLeft"));
    eprintln!("right eye painted shut: EyeBlinkRight {r_}, EyeBlinkLeft {l_}");
    assert!(r_ > 0.4 && l_ < 0.2, "right {r_}, left {l_}");
    // Both shut.
    let both = paint_shut(&right_shut, &opening("left_eye"));
    let f = t.track(&both, 0.25).unwrap().unwrap();
    let (r_, l_) = (weight(&f, "EyeBlinkRight"), weight(&f, "EyeBlinkLeft"));
    eprintln!("both painted shut: EyeBlinkRight {r_}, EyeBlinkLeft {l_}");
    assert!(r_ > 0.4 && l_ > 0.4, "right {r_}, left {l_}");
    // The face mesh's own lids hardly move: the eye model is what reads it.
    t.reset();
    t.options.refine_eyes = false;
    for k in 0..4 {
        t.track(&upright, k as f64 / 30.0).unwrap().unwrap();
    }
    let f = t.track(&both, 0.2).unwrap().unwrap();
    let (mr, ml) = (weight(&f, "EyeBlinkRight"), weight(&f, "EyeBlinkLeft"));
    eprintln!("the face mesh's lids alone: EyeBlinkRight {mr}, EyeBlinkLeft {ml}");
    assert!(mr < r_ && ml < l_, "mesh {mr} {ml}, refined {r_} {l_}");
}
