//! Tests of the metrics: a naive SSIM oracle, hand-worked values, scikit-image
//! reference numbers and the error cases.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ssim::gaussian_kernel;
use super::*;

fn view(data: &[f32], w: usize, h: usize, c: usize) -> ImageView<'_> {
    ImageView::new(data, w, h, c).unwrap()
}

fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got:.17}, want {want:.17} (diff {:e}, tol {tol:e})",
        (got - want).abs()
    );
}

fn err_text<T: std::fmt::Debug>(r: crate::Result<T>) -> String {
    r.expect_err("expected an error").to_string()
}

// ---------------------------------------------------------------- naive SSIM

/// scipy.ndimage's 'reflect' (half-sample symmetric) index: d c b a | a b c d | d c b a.
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let p = i.rem_euclid(2 * n);
    (if p < n { p } else { 2 * n - 1 - p }) as usize
}

/// SSIM by the book: the full map with direct 11x11 windowed sums over
/// reflect-padded images, cropped by 5, averaged over the masked pixels and
/// channels. Shares no code with the fast implementation.
fn naive_ssim(a: &[f32], b: &[f32], w: usize, h: usize, c: usize, mask: Option<&[bool]>) -> f64 {
    let sigma = 1.5f64;
    let r = (3.5 * sigma + 0.5) as isize;
    let g: Vec<f64> = (-r..=r)
        .map(|x| (-((x * x) as f64) / (2.0 * sigma * sigma)).exp())
        .collect();
    let gs: f64 = g.iter().sum();
    let n_window = ((2 * r + 1) * (2 * r + 1)) as f64;
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let (mut total, mut count) = (0.0, 0usize);
    for ch in 0..c {
        let px = |img: &[f32], x: isize, y: isize| {
            f64::from(img[(reflect(y, h) * w + reflect(x, w)) * c + ch])
        };
        let mut map = vec![0.0f64; w * h];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (mut mx, mut my, mut mxx, mut myy, mut mxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for dy in -r..=r {
                    for dx in -r..=r {
                        let wt = g[(dy + r) as usize] * g[(dx + r) as usize] / (gs * gs);
                        let (va, vb) = (px(a, x + dx, y + dy), px(b, x + dx, y + dy));
                        mx += wt * va;
                        my += wt * vb;
                        mxx += wt * va * va;
                        myy += wt * vb * vb;
                        mxy += wt * va * vb;
                    }
                }
                let k = n_window / (n_window - 1.0);
                let (vx, vy, cxy) = (
                    k * (mxx - mx * mx),
                    k * (myy - my * my),
                    k * (mxy - mx * my),
                );
                map[y as usize * w + x as usize] = (2.0 * mx * my + c1) * (2.0 * cxy + c2)
                    / ((mx * mx + my * my + c1) * (vx + vy + c2));
            }
        }
        let r = r as usize;
        for y in r..h - r {
            for x in r..w - r {
                if mask.is_none_or(|m| m[y * w + x]) {
                    total += map[y * w + x];
                    count += 1;
                }
            }
        }
    }
    total / count as f64
}

#[test]
fn reflect_is_half_sample_symmetric() {
    let got: Vec<usize> = (-3..8).map(|i| reflect(i, 5)).collect();
    assert_eq!(got, [2, 1, 0, 0, 1, 2, 3, 4, 4, 3, 2]);
}

#[test]
fn kernel_matches_scipy() {
    // scipy.ndimage._filters._gaussian_kernel1d(1.5, 0, 5)[5] and [0].
    let k = gaussian_kernel();
    assert_close(k[5], 0.26601172486179436, 1e-15, "centre tap");
    assert_close(k[0], 0.00102838008447911, 1e-15, "end tap");
    assert_close(k.iter().sum(), 1.0, 1e-15, "sum");
    for i in 0..SSIM_WINDOW {
        assert_eq!(k[i], k[SSIM_WINDOW - 1 - i]);
    }
}

#[test]
fn fast_ssim_matches_naive_on_random_images() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for &(w, h, c) in &[
        (11, 11, 1),
        (12, 11, 3),
        (13, 17, 1),
        (20, 15, 3),
        (31, 12, 1),
        (16, 40, 3),
    ] {
        let a: Vec<f32> = (0..w * h * c).map(|_| rng.random()).collect();
        let b: Vec<f32> = a
            .iter()
            .map(|&v| 0.7 * v + 0.3 * rng.random::<f32>())
            .collect();
        let mut mask: Vec<bool> = (0..w * h).map(|_| rng.random_bool(0.7)).collect();
        mask[(h / 2) * w + w / 2] = true;
        let (va, vb) = (view(&a, w, h, c), view(&b, w, h, c));
        for m in [None, Some(&mask[..])] {
            let got = ssim(&va, &vb, m).unwrap();
            let want = naive_ssim(&a, &b, w, h, c, m);
            assert_close(
                got,
                want,
                1e-9,
                &format!("{w}x{h}x{c} masked={}", m.is_some()),
            );
            assert!(
                got > 0.1 && got < 0.99,
                "{w}x{h}x{c}: ssim {got} is not informative"
            );
        }
    }
}

#[test]
fn ssim_of_identical_images_is_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let a: Vec<f32> = (0..14 * 12 * 3).map(|_| rng.random()).collect();
    let v = view(&a, 14, 12, 3);
    assert_close(ssim(&v, &v, None).unwrap(), 1.0, 1e-12, "ssim(a, a)");
    let flat = vec![0.5f32; 11 * 11];
    let f = view(&flat, 11, 11, 1);
    assert_close(ssim(&f, &f, None).unwrap(), 1.0, 1e-12, "flat");
}

#[test]
fn all_true_mask_equals_no_mask() {
    let (w, h, c) = (15, 13, 3);
    let a = pattern(h, w, c, 0.0, 0.05);
    let b = pattern(h, w, c, 0.5, 0.1);
    let (va, vb) = (view(&a, w, h, c), view(&b, w, h, c));
    let all = vec![true; w * h];
    assert_eq!(
        compare(&va, &vb, None).unwrap(),
        compare(&va, &vb, Some(&all)).unwrap()
    );
}

// ------------------------------------------------------ hand-worked MAE/PSNR

#[test]
fn mae_and_psnr_by_hand() {
    // Differences 0.125, 0, 0.25, 0 (all exact in f32).
    let a = [0.0f32, 0.5, 1.0, 0.25];
    let b = [0.125f32, 0.5, 0.75, 0.25];
    let (va, vb) = (view(&a, 2, 2, 1), view(&b, 2, 2, 1));
    // (0.125 + 0.25) / 4 * 255
    assert_close(mae(&va, &vb, None).unwrap(), 23.90625, 1e-12, "mae");
    // (0.125^2 + 0.25^2) / 4 = 1 / 51.2
    assert_close(mse(&va, &vb, None).unwrap(), 0.01953125, 1e-15, "mse");
    assert_close(
        psnr(&va, &vb, None).unwrap(),
        17.09269960975831,
        1e-12,
        "psnr",
    );
    // Only the two differing pixels: mean |d| = 0.1875, MSE = 1 / 25.6.
    let m = [true, false, true, false];
    assert_close(
        mae(&va, &vb, Some(&m)).unwrap(),
        47.8125,
        1e-12,
        "masked mae",
    );
    assert_close(
        psnr(&va, &vb, Some(&m)).unwrap(),
        14.082399653118497,
        1e-12,
        "masked psnr",
    );
    // Only equal pixels: MAE 0, PSNR infinite.
    let m = [false, true, false, true];
    assert_eq!(mae(&va, &vb, Some(&m)).unwrap(), 0.0);
    assert_eq!(psnr(&va, &vb, Some(&m)).unwrap(), f64::INFINITY);
}

#[test]
fn mae_and_psnr_average_over_channels() {
    // 2x1 RGB: differences 0.5 in one value of six.
    let a = [0.0f32, 0.0, 0.0, 1.0, 1.0, 1.0];
    let b = [0.0f32, 0.5, 0.0, 1.0, 1.0, 1.0];
    let (va, vb) = (view(&a, 2, 1, 3), view(&b, 2, 1, 3));
    assert_close(
        mae(&va, &vb, None).unwrap(),
        0.5 / 6.0 * 255.0,
        1e-12,
        "mae",
    );
    // MSE = 0.25 / 6 -> 10 log10(24)
    assert_close(
        psnr(&va, &vb, None).unwrap(),
        10.0 * 24f64.log10(),
        1e-12,
        "psnr",
    );
    let m = [true, false];
    assert_close(
        mae(&va, &vb, Some(&m)).unwrap(),
        0.5 / 3.0 * 255.0,
        1e-12,
        "masked",
    );
}

#[test]
fn psnr_of_identical_images_is_infinite() {
    let a = [0.3f32; 12];
    let v = view(&a, 2, 2, 3);
    assert_eq!(psnr(&v, &v, None).unwrap(), f64::INFINITY);
    assert_eq!(mae(&v, &v, None).unwrap(), 0.0);
}

#[test]
fn grey_uses_rec709_luma() {
    let rgb = [
        1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.5, 0.5,
    ];
    let g = to_grey(&view(&rgb, 2, 2, 3)).unwrap();
    assert_eq!(g, [0.2126, 0.7152, 0.0722, 0.5]);
    let mono = [0.1f32, 0.2];
    assert_eq!(to_grey(&view(&mono, 2, 1, 1)).unwrap(), mono);
    let rgba = [0.0f32; 8];
    let e = err_text(to_grey(&view(&rgba, 2, 1, 4)));
    assert!(e.contains("needs 1 or 3 channels, got 4"), "{e}");
}

// ------------------------------------------------------- scikit-image numbers

/// The image formula of `scripts/reference/metrics_reference.py`: channel `c`
/// of pixel `(x, y)`, computed in f64 and stored as f32.
fn pattern(h: usize, w: usize, c: usize, phase: f64, noise: f64) -> Vec<f32> {
    let mut v = Vec::with_capacity(h * w * c);
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let (x, y, ch) = (x as f64, y as f64, ch as f64);
                let val = 0.5
                    + 0.35
                        * (0.37 * x + 0.23 * y + 1.1 * ch + phase).sin()
                        * (0.11 * x - 0.19 * y + 0.5 * ch).cos()
                    + noise * (1.9 * x + 2.9 * y + 0.7 * ch).sin();
                v.push(val as f32);
            }
        }
    }
    v
}

/// The mask formula of the script.
fn mask_of(h: usize, w: usize) -> Vec<bool> {
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x + 2 * y) % 3 != 0))
        .collect()
}

/// One line of the script's output: `(h, w, c, phase_b, noise_a, noise_b, mae,
/// psnr, ssim, mae_masked, psnr_masked, ssim_masked)`.
type RefCase = (
    usize,
    usize,
    usize,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    Option<f64>,
);

#[test]
fn reference() {
    // Printed by `/work/venv-ref/bin/python scripts/reference/metrics_reference.py`
    // (venv: `python3 -m venv /work/venv-ref && /work/venv-ref/bin/pip install
    // scikit-image numpy`); rerun it and paste its lines here to regenerate.
    // They agree with this implementation to 1e-13 here; the tolerance leaves
    // room for a last-bit difference of `sin`/`cos` flipping an f32 pixel.
    // scikit-image 0.26.0, numpy 2.4.6
    // (h, w, c, phase_b, noise_a, noise_b, mae, psnr, ssim, mae_masked, psnr_masked, ssim_masked)
    #[rustfmt::skip]
    let cases: [RefCase; 4] = [
(13, 17, 1, 0.4, 0.0, 0.08, 19.113446482672142, 20.801459400342054, 0.774077747833499, 19.21730062487174, 20.722534260682156, Some(0.7719577972529124)),
(11, 11, 1, 0.2, 0.03, 0.0, 9.027285956400485, 27.4044480029213, 0.9821397398115926, 8.937056648544967, 27.52457059945343, None),
(24, 32, 3, 0.3, 0.05, 0.1, 13.207584878449174, 23.960374249213302, 0.9130025389779499, 13.184912748292845, 23.997163531534895, Some(0.9129856106026538)),
(40, 29, 3, 1.0, 0.0, 0.15, 41.29961947565958, 14.066934257415458, 0.3378782620112066, 41.13681270626318, 14.099134605779684, Some(0.33787747831061127)),
    ];
    for (h, w, c, phase_b, noise_a, noise_b, mae_r, psnr_r, ssim_r, mae_m, psnr_m, ssim_m) in cases
    {
        let what = format!("{w}x{h}x{c}");
        let a = pattern(h, w, c, 0.0, noise_a);
        let b = pattern(h, w, c, phase_b, noise_b);
        let (va, vb) = (view(&a, w, h, c), view(&b, w, h, c));
        let m = mask_of(h, w);
        assert_close(
            mae(&va, &vb, None).unwrap(),
            mae_r,
            1e-8,
            &format!("{what} mae"),
        );
        assert_close(
            psnr(&va, &vb, None).unwrap(),
            psnr_r,
            1e-8,
            &format!("{what} psnr"),
        );
        assert_close(
            ssim(&va, &vb, None).unwrap(),
            ssim_r,
            1e-8,
            &format!("{what} ssim"),
        );
        assert_close(
            mae(&va, &vb, Some(&m)).unwrap(),
            mae_m,
            1e-8,
            &format!("{what} mae m"),
        );
        let p = psnr(&va, &vb, Some(&m)).unwrap();
        assert_close(p, psnr_m, 1e-8, &format!("{what} psnr m"));
        match ssim_m {
            Some(s) => {
                let got = ssim(&va, &vb, Some(&m)).unwrap();
                assert_close(got, s, 1e-8, &format!("{what} ssim m"));
            }
            None => {
                let e = err_text(ssim(&va, &vb, Some(&m)));
                assert!(e.contains("mask selects no pixel at least 5 pixels"), "{e}");
            }
        }
    }
}

// ---------------------------------------------------------------- bad input

#[test]
fn view_rejects_wrong_lengths_and_zero_sizes() {
    let d = [0.0f32; 11];
    let e = err_text(ImageView::new(&d, 2, 2, 3));
    assert!(
        e.contains("2x2 with 3 channel(s) needs 12 values, got 11"),
        "{e}"
    );
    let e = err_text(ImageView::new(&[], 0, 2, 3));
    assert!(e.contains("must be non-zero"), "{e}");
    let e = err_text(ImageView::new(&d, usize::MAX, 2, 3));
    assert!(e.contains("too large"), "{e}");
}

#[test]
fn mismatched_images_are_refused() {
    let a = [0.0f32; 12];
    let (v223, v322, v214) = (view(&a, 2, 2, 3), view(&a, 3, 2, 2), view(&a, 3, 1, 4));
    for (x, y) in [(v223, v322), (v322, v214)] {
        for e in [
            err_text(mae(&x, &y, None)),
            err_text(psnr(&x, &y, None)),
            err_text(mse(&x, &y, None)),
            err_text(ssim(&x, &y, None)),
        ] {
            assert!(e.contains("the images differ in shape"), "{e}");
        }
    }
    let e = err_text(mae(&v223, &v322, None));
    assert!(
        e.contains("the first is 2x2 with 3 channel(s), the second 3x2"),
        "{e}"
    );
}

#[test]
fn bad_masks_are_refused() {
    let a = vec![0.25f32; 12 * 12];
    let v = view(&a, 12, 12, 1);
    let short = vec![true; 143];
    for e in [
        err_text(mae(&v, &v, Some(&short))),
        err_text(psnr(&v, &v, Some(&short))),
        err_text(ssim(&v, &v, Some(&short))),
    ] {
        assert!(
            e.contains("the mask has 143 entries but the images have 12x12 = 144"),
            "{e}"
        );
    }
    let none = vec![false; 144];
    for e in [
        err_text(mae(&v, &v, Some(&none))),
        err_text(psnr(&v, &v, Some(&none))),
        err_text(ssim(&v, &v, Some(&none))),
        err_text(compare(&v, &v, Some(&none))),
    ] {
        assert!(e.contains("the mask selects no pixel"), "{e}");
    }
    // Only border pixels: fine for MAE, but SSIM averages over the crop.
    let border: Vec<bool> = (0..144).map(|i| i % 12 < 5 || i / 12 >= 7).collect();
    assert_eq!(mae(&v, &v, Some(&border)).unwrap(), 0.0);
    let e = err_text(ssim(&v, &v, Some(&border)));
    assert!(
        e.contains("no pixel at least 5 pixels away from the border"),
        "{e}"
    );
}

#[test]
fn ssim_refuses_images_smaller_than_the_window() {
    for (w, h) in [(7, 7), (10, 10), (10, 11), (11, 6), (40, 3)] {
        let a = vec![0.5f32; w * h * 3];
        let v = view(&a, w, h, 3);
        let e = err_text(ssim(&v, &v, None));
        assert!(
            e.contains(&format!("the images are {w}x{h} but need at least 11x11")),
            "{e}"
        );
        // The per-pixel metrics have no size limit.
        assert_eq!(mae(&v, &v, None).unwrap(), 0.0);
    }
    let a = vec![0.5f32; 11 * 11];
    let v = view(&a, 11, 11, 1);
    assert!(ssim(&v, &v, None).is_ok());
}
