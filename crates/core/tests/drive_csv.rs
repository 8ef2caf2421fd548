//! Live Link Face CSV: parsing, timecodes, sampling, writing, the dataset
//! converter.

use std::path::Path;
use travatar_core::dataset::{Blendshapes, FrameRecord, HeadPose};
use travatar_core::drive::livelink_csv::{
    Timecode, from_dataset_blendshapes, head_angles, infer_fps,
};
use travatar_core::drive::{BlendshapeFrame, CsvClip, CsvOptions, Interpolation, arkit};

/// Under `drive::` so that `cargo test -p travatar-core drive` runs them.
mod drive {
    use super::*;

    fn header() -> String {
        let mut h = String::from("Timecode,BlendShapeCount");
        for n in arkit::NAMES
            .iter()
            .chain(&arkit::HEAD_NAMES)
            .chain(arkit::EYE_NAMES.iter().flatten())
        {
            h.push(',');
            h.push_str(n);
        }
        h
    }

    /// A full row: weight `i` is `base + i / 1000`, rotations `0.01 * (k + 1)`.
    fn row(tc: &str, base: f32) -> String {
        let mut r = format!("{tc},61");
        for i in 0..52 {
            r.push_str(&format!(",{}", base + i as f32 / 1000.0));
        }
        for k in 0..9 {
            r.push_str(&format!(",{}", 0.01 * (k + 1) as f32));
        }
        r
    }

    fn parse(text: &str) -> CsvClip {
        CsvClip::parse(text, Path::new("take.csv"), &CsvOptions::default()).unwrap()
    }

    #[test]
    fn timecode_parsing() {
        let tc = Timecode::parse("12:27:47:47.169").unwrap();
        assert_eq!(
            (tc.hours, tc.minutes, tc.seconds, tc.frame),
            (12, 27, 47, 47)
        );
        assert!((tc.subframe - 0.169).abs() < 1e-12);
        let s = tc.to_seconds(60.0);
        assert!((s - (12.0 * 3600.0 + 27.0 * 60.0 + 47.0 + 47.169 / 60.0)).abs() < 1e-9);
        // No sub-frame, drop-frame separator.
        assert_eq!(
            Timecode::parse("00:00:01;15").unwrap().to_seconds(30.0),
            1.5
        );
        for bad in [
            "",
            "1:2:3",
            "00:00:00:xx",
            "00:61:00:00",
            "00:00:00:01.",
            "a:b:c:d",
            "00:00:00:00:00",
        ] {
            assert!(Timecode::parse(bad).is_err(), "{bad:?} parsed");
        }
        // Round trip through the writer's format.
        let tc = Timecode::from_seconds(3723.5 + 0.25 / 60.0, 60.0);
        assert_eq!(tc.to_string(), "01:02:03:30.250");
        assert_eq!(
            Timecode::from_seconds(2.0 - 1e-12, 60.0).to_string(),
            "00:00:02:00.000"
        );
    }

    #[test]
    fn the_most_expressive_window_is_where_the_weights_are_largest() {
        // Six rows: quiet, quiet, loud, loud, quiet, quiet.
        let bases = [0.0, 0.0, 0.5, 0.6, 0.0, 0.1];
        let mut text = header();
        for (k, b) in bases.iter().enumerate() {
            text.push('\n');
            text.push_str(&row(&format!("10:00:00:{k:02}.000"), *b));
        }
        let clip = parse(&text);
        let step = 1.0 / clip.fps();
        let (a, b) = clip.most_expressive(2.0 * step);
        let t2 = clip.frames()[2].time;
        assert!(
            (a - t2).abs() < 1e-9 && (b - (t2 + 2.0 * step)).abs() < 1e-9,
            "{a} {b}"
        );
        // A window longer than the clip is the clip.
        assert_eq!(clip.most_expressive(10.0), (0.0, clip.duration()));
    }

    #[test]
    fn fps_inference() {
        assert_eq!(infer_fps(59), 60.0);
        assert_eq!(infer_fps(58), 60.0); // every other frame of 60
        assert_eq!(infer_fps(29), 30.0);
        assert_eq!(infer_fps(19), 20.0);
        assert_eq!(infer_fps(23), 24.0);
        assert_eq!(infer_fps(299), 300.0);
    }

    #[test]
    fn parses_a_full_file() {
        let text = format!(
            "{}\n{}\n{}\n{}\n",
            header(),
            row("10:00:00:58.000", 0.1),
            row("10:00:00:59.000", 0.2),
            row("10:00:01:00.500", 0.3)
        );
        let clip = parse(&text);
        assert_eq!(clip.len(), 3);
        assert_eq!(clip.fps(), 60.0);
        assert!(clip.fps_inferred());
        assert!(clip.warnings().is_empty(), "{:?}", clip.warnings());
        assert!(clip.missing_channels().is_empty());
        assert!((clip.start_seconds() - (36000.0 + 58.0 / 60.0)).abs() < 1e-9);
        let f = &clip.frames()[1];
        assert!((f.time - 1.0 / 60.0).abs() < 1e-9);
        assert!((f.weights[17] - (0.2 + 0.017)).abs() < 1e-6);
        assert!((f.weight("jawopen").unwrap() - (0.2 + 0.017)).abs() < 1e-6);
        let rot = |k: usize| 0.01 * (k + 1) as f32;
        assert_eq!(f.head, Some([rot(0), rot(1), rot(2)]));
        assert_eq!(
            f.eyes,
            Some([[rot(3), rot(4), rot(5)], [rot(6), rot(7), rot(8)]])
        );
        assert!((clip.frames()[2].time - 2.5 / 60.0).abs() < 1e-9);
        assert!((clip.duration() - 3.5 / 60.0).abs() < 1e-9);
    }

    #[test]
    fn names_are_case_insensitive_reordered_and_may_be_missing() {
        // camelCase names, reversed order, no eyes, no BlendShapeCount, only
        // three blendshapes and one head channel, CRLF line ends and a BOM.
        let text = "\u{feff}mouthSmileLeft,JAWOPEN,headYaw,timecode,eyeblinkleft\r\n\
                0.5,0.25,0.1,00:00:00:00.000,1\r\n\
                0.75,0.5,0.2,00:00:00:01.000,0\r\n";
        let clip = CsvClip::parse(
            text,
            Path::new("x.csv"),
            &CsvOptions {
                fps: Some(30.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert!(clip.warnings().is_empty(), "{:?}", clip.warnings());
        assert_eq!(clip.missing_channels().len(), 49);
        assert!(clip.missing_channels().contains(&"TongueOut"));
        let f = clip.frames()[1];
        assert_eq!(f.weight("MouthSmileLeft"), Some(0.75));
        assert_eq!(f.weight("JawOpen"), Some(0.5));
        assert_eq!(f.weight("EyeBlinkLeft"), Some(0.0));
        assert_eq!(f.weight("TongueOut"), Some(0.0));
        assert_eq!(f.head, Some([0.2, 0.0, 0.0]));
        assert_eq!(f.eyes, None);
        assert!((f.time - 1.0 / 30.0).abs() < 1e-12);
    }

    #[test]
    fn unknown_columns_warn_once() {
        let text = "Timecode,JawOpen,Foo,Bar\n00:00:00:00,0.5,1,2\n00:00:00:01,0.6,1,2\n";
        let clip = CsvClip::parse(
            text,
            Path::new("x.csv"),
            &CsvOptions {
                fps: Some(60.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(clip.warnings().len(), 1, "{:?}", clip.warnings());
        let w = &clip.warnings()[0];
        assert!(
            w.contains("x.csv") && w.contains("Foo") && w.contains("Bar"),
            "{w}"
        );
        assert_eq!(clip.len(), 2);
    }

    #[test]
    fn malformed_lines_are_skipped_with_a_warning() {
        let text = format!(
            "{}\n{}\n{}\n{}\n\n{}\n{}\n",
            header(),
            row("00:00:00:00.000", 0.1),
            row("00:00:00:01.000", 0.2).replace(",0.2,", ",oops,"),
            "00:00:00:02.000,61,0.5", // too few cells
            row("not-a-timecode", 0.3),
            row("00:00:00:03.000", 0.4),
        );
        let clip = CsvClip::parse(
            &text,
            Path::new("dir/take.csv"),
            &CsvOptions {
                fps: Some(60.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(clip.len(), 2);
        let w = clip.warnings();
        assert_eq!(w.len(), 3, "{w:?}");
        assert!(
            w[0].contains("dir/take.csv") && w[0].contains("line 3"),
            "{}",
            w[0]
        );
        assert!(w[0].contains("oops"), "{}", w[0]);
        assert!(w[1].contains("line 4"), "{}", w[1]);
        assert!(w[2].contains("line 6"), "{}", w[2]);
        assert!((clip.frames()[1].time - 3.0 / 60.0).abs() < 1e-12);
    }

    #[test]
    fn times_must_increase_and_frames_fit_the_rate() {
        let text = format!(
            "{}\n{}\n{}\n{}\n{}\n",
            header(),
            row("00:00:00:10.000", 0.1),
            row("00:00:00:10.000", 0.2), // repeats
            row("00:00:00:40.000", 0.3), // frame 40 at 30 fps
            row("00:00:00:11.000", 0.4),
        );
        let clip = CsvClip::parse(
            &text,
            Path::new("t.csv"),
            &CsvOptions {
                fps: Some(30.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(clip.len(), 2);
        assert_eq!(clip.warnings().len(), 2, "{:?}", clip.warnings());
        assert!(clip.warnings()[0].contains("line 3"));
        assert!(clip.warnings()[1].contains("line 4"));
    }

    #[test]
    fn crossing_midnight() {
        let text = "Timecode,JawOpen\n23:59:59:59,0\n00:00:00:00,1\n";
        let clip = parse(text);
        assert_eq!(clip.len(), 2);
        assert!((clip.frames()[1].time - 1.0 / 60.0).abs() < 1e-9);
    }

    #[test]
    fn errors_name_the_file() {
        for text in ["", "\n\n", "JawOpen,MouthLeft\n0,1\n"] {
            let e = CsvClip::parse(text, Path::new("bad.csv"), &CsvOptions::default()).unwrap_err();
            assert!(e.to_string().contains("bad.csv"), "{e}");
        }
        // A header and no valid rows.
        let e = CsvClip::parse(
            "Timecode,JawOpen\n00:00:00:00,x\n",
            Path::new("bad.csv"),
            &CsvOptions::default(),
        )
        .unwrap_err();
        let m = e.to_string();
        assert!(m.contains("bad.csv") && m.contains("no valid rows"), "{m}");
        let e =
            CsvClip::load(Path::new("/nonexistent/take.csv"), &CsvOptions::default()).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/take.csv"));
        let e = CsvClip::parse(
            "Timecode\n00:00:00:00\n",
            Path::new("a.csv"),
            &CsvOptions {
                fps: Some(0.0),
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("a.csv"));
    }

    #[test]
    fn many_malformed_lines_are_capped() {
        let mut text = String::from("Timecode,JawOpen\n00:00:00:00,0\n");
        for _ in 0..200 {
            text.push_str("garbage\n");
        }
        let clip = parse(&text);
        let w = clip.warnings();
        assert!(w.len() <= 52, "{}", w.len());
        assert!(
            w.last().unwrap().contains("more malformed"),
            "{:?}",
            w.last()
        );
    }

    /// A clip with JawOpen = row index, 10 rows at 10 fps.
    fn ramp(fps: f64) -> CsvClip {
        let frames = (0..10)
            .map(|i| {
                let mut f = BlendshapeFrame {
                    time: i as f64 / fps,
                    head: Some([i as f32, 0.0, 0.0]),
                    ..Default::default()
                };
                f.set_weight("JawOpen", i as f32);
                f
            })
            .collect();
        CsvClip::from_frames(frames, fps).unwrap()
    }

    fn jaw(f: &BlendshapeFrame) -> f32 {
        f.weight("JawOpen").unwrap()
    }

    #[test]
    fn sampling_interpolates_and_clamps() {
        let clip = ramp(10.0);
        assert!((clip.duration() - 1.0).abs() < 1e-12);
        let f = clip.sample(0.25, false, 1.0);
        assert!((jaw(&f) - 2.5).abs() < 1e-5);
        assert_eq!(f.head.unwrap()[0], jaw(&f));
        assert!((f.time - 0.25).abs() < 1e-12);
        let n = clip.sample_with(0.26, false, 1.0, Interpolation::Nearest);
        assert_eq!(jaw(&n), 3.0);
        let n = clip.sample_with(0.24, false, 1.0, Interpolation::Nearest);
        assert_eq!(jaw(&n), 2.0);
        // Clamped at both ends when not looping.
        assert_eq!(jaw(&clip.sample(5.0, false, 1.0)), 9.0);
        assert_eq!(jaw(&clip.sample(-1.0, false, 1.0)), 0.0);
        assert_eq!(jaw(&clip.sample(f64::NAN, false, 1.0)), 0.0);
        // Exactly on rows.
        for i in 0..10 {
            assert!((jaw(&clip.sample(i as f64 / 10.0, false, 1.0)) - i as f32).abs() < 1e-4);
        }
    }

    #[test]
    fn looping_and_speed() {
        let clip = ramp(10.0);
        // Looping wraps with period = duration (1 s).
        let a = clip.sample(0.25, true, 1.0);
        let b = clip.sample(3.25, true, 1.0);
        assert!((jaw(&a) - jaw(&b)).abs() < 1e-4);
        assert!((b.time - 0.25).abs() < 1e-9);
        // The last frame interval blends the last row back into the first.
        let w = clip.sample(0.95, true, 1.0);
        assert!((jaw(&w) - 4.5).abs() < 1e-4, "{}", jaw(&w));
        assert!(jaw(&clip.sample(0.95, false, 1.0)) == 9.0);
        // Speed scales clip time.
        let s = clip.sample(0.125, false, 2.0);
        assert!((jaw(&s) - 2.5).abs() < 1e-4);
        assert!((s.time - 0.25).abs() < 1e-12);
        // Backwards, looping: -0.25 s is 0.75 s.
        let r = clip.sample(0.25, true, -1.0);
        assert!((jaw(&r) - 7.5).abs() < 1e-4);
        // Speed 0 holds the first row.
        assert_eq!(jaw(&clip.sample(123.0, true, 0.0)), 0.0);
    }

    #[test]
    fn writes_what_it_reads() {
        let text = format!(
            "{}\n{}\n{}\n{}\n",
            header(),
            row("01:00:00:58.000", 0.1),
            row("01:00:00:59.000", 0.2),
            row("01:00:01:00.000", 0.3)
        );
        let clip = parse(&text);
        let again = CsvClip::parse(
            &clip.to_csv(),
            Path::new("again.csv"),
            &CsvOptions {
                fps: Some(60.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(again.len(), 3);
        assert!((again.start_seconds() - clip.start_seconds()).abs() < 1e-9);
        assert!(again.to_csv().starts_with(&header()));
        for (a, b) in clip.frames().iter().zip(again.frames()) {
            assert!((a.time - b.time).abs() < 1e-9);
            for i in 0..52 {
                assert!((a.weights[i] - b.weights[i]).abs() < 2e-6);
            }
            let (ha, hb) = (a.head.unwrap(), b.head.unwrap());
            let (ea, eb) = (a.eyes.unwrap(), b.eyes.unwrap());
            for k in 0..3 {
                assert!((ha[k] - hb[k]).abs() < 2e-6);
                assert!((ea[0][k] - eb[0][k]).abs() < 2e-6);
                assert!((ea[1][k] - eb[1][k]).abs() < 2e-6);
            }
        }
    }

    fn pose(yaw: f32, pitch: f32, roll: f32) -> HeadPose {
        let q = glam::Quat::from_rotation_y(yaw)
            * glam::Quat::from_rotation_x(pitch)
            * glam::Quat::from_rotation_z(roll);
        let m = glam::Mat3::from_quat(q);
        HeadPose {
            r: [0, 1, 2].map(|i| [0, 1, 2].map(|j| m.col(j)[i] as f64)),
            t: [0.0; 3],
        }
    }

    #[test]
    fn head_angles_invert_the_synthetic_pose() {
        let a = head_angles(&pose(0.3, -0.15, 0.08));
        assert!(
            (a[0] - 0.3).abs() < 1e-5 && (a[1] + 0.15).abs() < 1e-5 && (a[2] - 0.08).abs() < 1e-5,
            "{a:?}"
        );
    }

    #[test]
    fn dataset_blendshapes_convert_and_resample() {
        let b = Blendshapes {
            names: vec!["jawOpen".into(), "eyeBlinkLeft".into(), "notAShape".into()],
            rows: (0..5)
                .map(|i| (i, vec![i as f32 / 4.0, 1.0, 7.0]))
                .collect(),
        };
        let frames: Vec<FrameRecord> = (0..5)
            .map(|i| FrameRecord {
                index: i,
                time: i as f64 * 0.05,
                segment: "s".into(),
                light: vec![],
                head_pose: Some(pose(0.1 * i as f32, 0.0, 0.0)),
            })
            .collect();
        let clip = from_dataset_blendshapes(&b, &frames, 60.0).unwrap();
        // 0.2 s at 60 fps: 13 rows.
        assert_eq!(clip.len(), 13);
        assert_eq!(clip.fps(), 60.0);
        assert_eq!(clip.warnings().len(), 1);
        assert!(clip.warnings()[0].contains("notAShape"));
        assert_eq!(clip.missing_channels().len(), 50);
        let f = clip.frames()[3]; // 0.05 s = dataset frame 1
        assert!((jaw(&f) - 0.25).abs() < 1e-5);
        assert!((f.head.unwrap()[0] - 0.1).abs() < 1e-5);
        assert_eq!(f.weight("EyeBlinkLeft"), Some(1.0));
        let mid = clip.frames()[1]; // 1/60 s, a third of the way to frame 1
        assert!((jaw(&mid) - 0.25 / 3.0).abs() < 1e-5);
        // It writes and reads back as a Live Link Face CSV.
        let back =
            CsvClip::parse(&clip.to_csv(), Path::new("s.csv"), &CsvOptions::default()).unwrap();
        assert_eq!(back.len(), 13);
        // 13 rows within one second of timecode: fps inferred as 15, with a
        // warning; given the rate, it is exact.
        assert!(back.fps_inferred());
        assert!(back.warnings().iter().any(|w| w.contains("inferred")));
        // A row naming a frame that does not exist is an error.
        let mut bad = b.clone();
        bad.rows.push((99, vec![0.0, 0.0, 0.0]));
        assert!(from_dataset_blendshapes(&bad, &frames, 60.0).is_err());
    }

    #[test]
    fn shipped_clip_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/clips/synthetic.csv");
        let clip = CsvClip::load(&path, &CsvOptions::default()).unwrap();
        assert!(clip.warnings().is_empty(), "{:?}", clip.warnings());
        assert_eq!(clip.fps(), 60.0);
        assert!(clip.duration() > 2.0, "{}", clip.duration());
        assert!(
            clip.frames()
                .iter()
                .any(|f| f.weight("JawOpen").unwrap() > 0.3)
        );
        assert!(clip.frames()[0].head.is_some());
        assert_eq!(clip.len(), 142);
        assert!(clip.missing_channels().is_empty());
    }
}
