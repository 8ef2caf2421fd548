//! Tests of the reference marcher: analytic images, an independent f64
//! brute-force marcher (no acceleration structure) as oracle, and gradient
//! checks against central finite differences of that f64 marcher.

use super::*;
use crate::primitives::{rodrigues, rodrigues_backward};
use glam::{DMat3, DVec3, DVec4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------- an independent f64 brute-force marcher ----------

#[derive(Clone, Copy, Debug)]
struct P64 {
    pos: DVec3,
    rot: DMat3,
    scale: DVec3,
}

fn p64(p: &Primitive) -> P64 {
    P64 {
        pos: p.position.as_dvec3(),
        rot: p.rotation.as_dmat3(),
        scale: p.scale.as_dvec3(),
    }
}

fn trilinear64(vox: &[f64], m: usize, prim: usize, y: DVec3) -> DVec4 {
    let mut i0 = [0usize; 3];
    let mut fr = [0f64; 3];
    for k in 0..3 {
        let f = ((y[k] + 1.0) * 0.5 * m as f64 - 0.5).clamp(0.0, (m - 1) as f64);
        i0[k] = (f.floor() as usize).min(m - 1);
        fr[k] = f - i0[k] as f64;
    }
    let mut s = DVec4::ZERO;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = [dx, dy, dz]
                    .iter()
                    .enumerate()
                    .map(|(k, &d)| if d == 0 { 1.0 - fr[k] } else { fr[k] })
                    .product::<f64>();
                let (x, yy, z) = (
                    (i0[0] + dx).min(m - 1),
                    (i0[1] + dy).min(m - 1),
                    (i0[2] + dz).min(m - 1),
                );
                let o = (((prim * m + z) * m + yy) * m + x) * 4;
                s += DVec4::new(vox[o], vox[o + 1], vox[o + 2], vox[o + 3]) * w;
            }
        }
    }
    s
}

struct Brute {
    rgb: Vec<DVec3>,
    alpha: Vec<f64>,
    samples: u64,
}

/// Marches every ray through every primitive at every step, in f64.
fn brute(
    rays: &[Ray],
    pose: &HeadPose,
    prims: &[P64],
    vox: &[f64],
    m: usize,
    dt: f64,
    vr: f64,
) -> Brute {
    let rt = pose.rotation.as_dmat3().transpose();
    let th = pose.translation.as_dvec3();
    let mut out = Brute {
        rgb: vec![],
        alpha: vec![],
        samples: 0,
    };
    for r in rays {
        let o = rt * (r.origin.as_dvec3() - th) / vr;
        let d = (rt * r.direction.as_dvec3()).normalize();
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for k in 0..3 {
            let (a, b) = ((-1.0 - o[k]) / d[k], (1.0 - o[k]) / d[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        t0 = t0.max(0.0);
        let (mut rgb, mut acc) = (DVec3::ZERO, 0.0f64);
        if t0 <= t1 {
            let mut k = (t0 / dt).ceil();
            'ray: while k * dt <= t1 {
                let x = o + d * (k * dt);
                for (i, p) in prims.iter().enumerate() {
                    let y = p.scale * (p.rot.transpose() * (x - p.pos));
                    if y.abs().max_element() >= 1.0 {
                        continue;
                    }
                    let s = trilinear64(vox, m, i, y);
                    let fade = (-8.0 * (y.x.powi(8) + y.y.powi(8) + y.z.powi(8))).exp();
                    let new = acc + s.w * fade * dt;
                    let c = new.min(1.0) - acc;
                    rgb += s.truncate() * c;
                    acc += c;
                    out.samples += 1;
                    if new >= 1.0 {
                        acc = 1.0;
                        break 'ray;
                    }
                }
                k += 1.0;
            }
        }
        out.rgb.push(rgb);
        out.alpha.push(acc);
    }
    out
}

// ---------- scenes ----------

fn camera(size: u32, dist_mm: f64, focal: f64) -> Camera {
    look_at(
        "test",
        size,
        size,
        focal,
        DVec3::new(0.0, 0.0, dist_mm),
        DVec3::ZERO,
        DVec3::Y,
    )
}

fn constant_voxels(n: usize, m: usize, rgba: [f32; 4]) -> Vec<f32> {
    (0..voxels_len(n, m)).map(|i| rgba[i % 4]).collect()
}

fn axis_box(pos: Vec3, scale: Vec3) -> Primitive {
    Primitive {
        position: pos,
        rotation: Mat3::IDENTITY,
        scale,
    }
}

fn random_scene(seed: u64, n: usize, m: usize, sigma: f32) -> (Vec<Primitive>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = |a: f32, b: f32| a + (b - a) * rng.random::<f32>();
    let prims: Vec<Primitive> = (0..n)
        .map(|_| Primitive {
            position: Vec3::new(u(-0.25, 0.25), u(-0.25, 0.25), u(-0.25, 0.25)),
            rotation: rodrigues(Vec3::new(u(-2.0, 2.0), u(-2.0, 2.0), u(-2.0, 2.0))),
            scale: Vec3::new(u(2.0, 4.0), u(2.0, 4.0), u(2.0, 4.0)),
        })
        .collect();
    let vox = (0..voxels_len(n, m))
        .map(|i| {
            if i % 4 == 3 {
                sigma * u(0.2, 1.0)
            } else {
                u(0.0, 1.0)
            }
        })
        .collect();
    (prims, vox)
}

fn render_simple(
    cam: &Camera,
    pose: &HeadPose,
    prims: &[Primitive],
    vox: &[f32],
    m: usize,
) -> Rendered {
    let vol = Volume {
        primitives: prims,
        voxels: vox,
        m,
    };
    render(
        cam,
        pose,
        &vol,
        &Background::Black,
        &MarchOptions::default(),
    )
    .unwrap()
}

fn fade64(y: DVec3) -> f64 {
    (-8.0 * (y.x.powi(8) + y.y.powi(8) + y.z.powi(8))).exp()
}

// ---------- forward ----------

#[test]
fn single_box_matches_analytic_alpha() {
    // A box of half-extent 0.5 (scale 2) at the origin, constant colour and
    // density; expected alpha = min(1, sigma dt sum_k fade(y(t_k))) over the
    // sample points inside, built here from the ray alone.
    for sigma in [1.0f32, 1.7, 40.0] {
        let cam = camera(24, 1000.0, 60.0);
        let colour = [0.2f32, 0.5, 0.8];
        let prims = [axis_box(Vec3::ZERO, Vec3::splat(2.0))];
        let vox = constant_voxels(1, 4, [colour[0], colour[1], colour[2], sigma]);
        let img = render_simple(&cam, &HeadPose::IDENTITY, &prims, &vox, 4);
        let dt = DEFAULT_DT as f64;
        let mut n_inside = 0;
        for (i, ray) in camera_rays(&cam).iter().enumerate() {
            let o = ray.origin.as_dvec3() / 256.0;
            let d = ray.direction.as_dvec3().normalize();
            let mut sum = 0.0;
            let mut a = 0.0f64;
            for k in 0..2000 {
                let y = (o + d * (k as f64 * dt)) * 2.0;
                if y.abs().max_element() < 1.0 {
                    sum += fade64(y);
                    a = (sigma as f64 * dt * sum).min(1.0);
                    if a >= 1.0 {
                        break;
                    }
                }
            }
            if sum > 0.0 {
                n_inside += 1;
            }
            let got = img.alpha[i] as f64;
            assert!(
                (got - a).abs() < 2e-6,
                "sigma {sigma} pixel {i}: alpha {got} expected {a}"
            );
            for (c, &col) in colour.iter().enumerate() {
                let want = col as f64 * a;
                assert!((img.rgb[3 * i + c] as f64 - want).abs() < 2e-6);
            }
        }
        assert!(n_inside > 100, "the box should cover much of the image");
        // The central ray against the continuous integral
        // sigma * (1/2) * int_{-1}^{1} exp(-8 u^8) du (path half-length 0.5).
        let centre = (12 * 24 + 12) as usize;
        let n = 100_000;
        let integral: f64 = (0..n)
            .map(|k| {
                let u = -1.0 + 2.0 * (k as f64 + 0.5) / n as f64;
                (-8.0 * u.powi(8)).exp() * 2.0 / n as f64
            })
            .sum();
        let cont = (sigma as f64 * 0.5 * integral).min(1.0);
        assert!(
            (img.alpha[centre] as f64 - cont).abs() < 2.0 * sigma as f64 * dt,
            "centre alpha {} vs continuous {cont}",
            img.alpha[centre]
        );
    }
}

#[test]
fn saturated_box_is_opaque_with_its_colour() {
    let cam = camera(16, 1000.0, 40.0);
    let prims = [axis_box(Vec3::ZERO, Vec3::splat(2.0))];
    let vox = constant_voxels(1, 2, [0.3, 0.6, 0.9, 50.0]);
    let img = render_simple(&cam, &HeadPose::IDENTITY, &prims, &vox, 2);
    let centre = 8 * 16 + 8;
    assert_eq!(img.alpha[centre], 1.0);
    for (c, want) in [0.3f32, 0.6, 0.9].iter().enumerate() {
        assert!((img.rgb[3 * centre + c] - want).abs() < 1e-6);
    }
    assert!(img.stats.rays_saturated > 0);
}

#[test]
fn rotated_box_equals_axis_aligned_with_swapped_scales() {
    let cam = look_at(
        "c",
        32,
        32,
        50.0,
        DVec3::new(300.0, 200.0, 900.0),
        DVec3::ZERO,
        DVec3::Y,
    );
    let vox = constant_voxels(1, 3, [0.9, 0.4, 0.1, 3.0]);
    let pos = Vec3::new(0.05, -0.02, 0.1);
    let a = render_simple(
        &cam,
        &HeadPose::IDENTITY,
        &[axis_box(pos, Vec3::new(2.0, 3.0, 4.0))],
        &vox,
        3,
    );
    let rot = Primitive {
        position: pos,
        rotation: Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2),
        scale: Vec3::new(3.0, 2.0, 4.0),
    };
    let b = render_simple(&cam, &HeadPose::IDENTITY, &[rot], &vox, 3);
    let err = a
        .alpha
        .iter()
        .zip(&b.alpha)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(err < 1e-4, "alpha differs by {err}");
    assert!(a.alpha.iter().sum::<f32>() > 10.0);
}

fn max_diff_vs_brute(
    cam: &Camera,
    pose: &HeadPose,
    prims: &[Primitive],
    vox: &[f32],
    m: usize,
) -> (f64, Rendered, Brute) {
    let img = render_simple(cam, pose, prims, vox, m);
    let p: Vec<P64> = prims.iter().map(p64).collect();
    let v: Vec<f64> = vox.iter().map(|&x| x as f64).collect();
    let b = brute(&camera_rays(cam), pose, &p, &v, m, DEFAULT_DT as f64, 256.0);
    let mut err = 0.0f64;
    for i in 0..b.alpha.len() {
        err = err.max((img.alpha[i] as f64 - b.alpha[i]).abs());
        for c in 0..3 {
            err = err.max((img.rgb[3 * i + c] as f64 - b.rgb[i][c]).abs());
        }
    }
    (err, img, b)
}

#[test]
fn matches_brute_force_on_random_rotated_overlapping_scenes() {
    let pose = HeadPose {
        rotation: rodrigues(Vec3::new(0.1, -0.4, 0.2)),
        translation: Vec3::new(10.0, -20.0, 15.0),
    };
    for (seed, sigma, m) in [(1u64, 1.0f32, 4usize), (2, 8.0, 3), (3, 30.0, 5)] {
        for pose in [HeadPose::IDENTITY, pose] {
            let (prims, vox) = random_scene(seed, 12, m, sigma);
            let cam = camera(40, 1000.0, 70.0);
            let (err, img, b) = max_diff_vs_brute(&cam, &pose, &prims, &vox, m);
            assert!(err < 1e-4, "seed {seed}: max difference {err}");
            // Every accumulated sample counted once (the f32 and f64 inside
            // tests may disagree on a sample exactly at a face).
            let (s, bs) = (img.stats.samples as f64, b.samples as f64);
            assert!(
                (s - bs).abs() <= 1e-3 * bs,
                "samples {s} vs brute force {bs}"
            );
            assert!(img.alpha.iter().filter(|&&a| a > 0.0).count() > 200);
        }
    }
}

#[test]
fn overlapping_primitives_accumulate_in_index_order() {
    let cam = camera(8, 1000.0, 20.0);
    let prims = [
        axis_box(Vec3::ZERO, Vec3::splat(2.0)),
        axis_box(Vec3::ZERO, Vec3::splat(2.0)),
    ];
    let centre = 4 * 8 + 4;
    // Thin densities add up.
    let mut vox = constant_voxels(2, 2, [1.0, 0.0, 0.0, 0.3]);
    for v in vox[32..].chunks_mut(4) {
        v.copy_from_slice(&[0.0, 0.0, 1.0, 0.5]);
    }
    let both = render_simple(&cam, &HeadPose::IDENTITY, &prims, &vox, 2);
    let one = render_simple(&cam, &HeadPose::IDENTITY, &prims[..1], &vox[..32], 2);
    let ratio = both.alpha[centre] / one.alpha[centre];
    assert!((ratio - 0.8 / 0.3).abs() < 1e-4, "ratio {ratio}");
    // Dense: the first sample point saturates, primitive 0 (red) first.
    for v in vox.chunks_mut(4) {
        v[3] = 1e6;
    }
    let dense = render_simple(&cam, &HeadPose::IDENTITY, &prims, &vox, 2);
    assert_eq!(dense.alpha[centre], 1.0);
    assert_eq!(&dense.rgb[3 * centre..3 * centre + 3], &[1.0, 0.0, 0.0]);
    let swapped: Vec<f32> = vox[32..].iter().chain(&vox[..32]).copied().collect();
    let dense = render_simple(&cam, &HeadPose::IDENTITY, &prims, &swapped, 2);
    assert_eq!(&dense.rgb[3 * centre..3 * centre + 3], &[0.0, 0.0, 1.0]);
}

#[test]
fn dense_front_primitive_hides_the_one_behind() {
    let cam = camera(16, 1000.0, 40.0);
    // Camera on +z looking at -z: the front box is at larger z.
    let front = axis_box(Vec3::new(0.0, 0.0, 0.3), Vec3::splat(4.0));
    let back = axis_box(Vec3::new(0.0, 0.0, -0.3), Vec3::splat(2.0));
    let mut vox = constant_voxels(2, 2, [1.0, 0.0, 0.0, 1e5]);
    for v in vox[..32].chunks_mut(4) {
        v.copy_from_slice(&[0.0, 0.0, 1.0, 5.0]);
    }
    // Index 0 is the back (blue) one: index order must not beat depth order.
    let img = render_simple(&cam, &HeadPose::IDENTITY, &[back, front], &vox, 2);
    let alone = render_simple(&cam, &HeadPose::IDENTITY, &[back], &vox[..32], 2);
    let centre = 8 * 16 + 8;
    assert_eq!(img.alpha[centre], 1.0);
    assert!((img.rgb[3 * centre] - 1.0).abs() < 1e-6);
    assert_eq!(
        img.rgb[3 * centre + 2],
        0.0,
        "nothing behind the saturated box contributes"
    );
    assert!(alone.rgb[3 * centre + 2] > 0.5);
    assert!(
        img.stats.samples < alone.stats.samples,
        "rays stop at saturation"
    );
}

#[test]
fn background_blends_as_premultiplied_over() {
    let cam = camera(16, 1000.0, 40.0);
    let (prims, vox) = random_scene(7, 5, 3, 2.0);
    let vol = Volume {
        primitives: &prims,
        voxels: &vox,
        m: 3,
    };
    let opts = MarchOptions::default();
    let bg_img: Vec<f32> = (0..16 * 16 * 3).map(|i| (i % 7) as f32 / 7.0).collect();
    let black = render(&cam, &HeadPose::IDENTITY, &vol, &Background::Black, &opts).unwrap();
    assert_eq!(black.image, black.rgb);
    for bg in [
        Background::Color([0.2, 0.4, 0.6]),
        Background::Image(&bg_img),
    ] {
        let r = render(&cam, &HeadPose::IDENTITY, &vol, &bg, &opts).unwrap();
        let mut misses = 0;
        for i in 0..256 {
            for c in 0..3 {
                let b = match bg {
                    Background::Color(col) => col[c],
                    Background::Image(im) => im[3 * i + c],
                    Background::Black => 0.0,
                };
                let want = r.rgb[3 * i + c] + (1.0 - r.alpha[i]) * b;
                assert_eq!(r.image[3 * i + c], want);
                if r.alpha[i] == 0.0 {
                    assert_eq!(r.image[3 * i + c], b);
                    misses += 1;
                }
            }
        }
        assert!(misses > 0);
    }
}

#[test]
fn bvh_gathers_exactly_the_boxes_a_linear_scan_finds() {
    let (prims, _) = random_scene(11, 300, 2, 1.0);
    let prims: Vec<Primitive> = prims
        .into_iter()
        .map(|p| Primitive {
            position: p.position * 3.0,
            scale: p.scale * 4.0,
            ..p
        })
        .collect();
    let maps: Vec<sample::LocalMap> = prims.iter().map(sample::LocalMap::new).collect();
    let b = bvh::Bvh::build(&maps);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..500 {
        let o = Vec3::new(rng.random(), rng.random(), rng.random()) * 4.0 - 2.0;
        let d = (Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5).normalize();
        let inv = camera::safe_recip(d);
        let mut got = vec![];
        b.gather(o, inv, 0.0, 10.0, &mut got);
        let mut got: Vec<u32> = got.iter().map(|h| h.prim).collect();
        got.sort();
        let want: Vec<u32> = (0..prims.len() as u32)
            .filter(|&i| {
                let (lo, hi) = bvh::aabb(&maps[i as usize]);
                camera::slab(o, inv, lo, hi)
                    .is_some_and(|(a, b)| a <= 10.0 && b >= 0.0 && a.max(0.0) <= b.min(10.0))
            })
            .collect();
        assert_eq!(got, want);
    }
}

#[test]
fn distorted_pixel_rays_project_back_to_their_pixel() {
    let mut cam = camera(64, 1000.0, 80.0);
    cam.dist = [-0.2, 0.05, 0.001, -0.002, 0.01];
    cam.k[0][1] = 0.5;
    for (u, v) in [(0.5, 0.5), (32.5, 10.5), (63.5, 63.5)] {
        let r = pixel_ray(&cam, u, v);
        let xc = cam.rotation() * r.direction.as_dvec3();
        let (x, y) = (xc.x / xc.z, xc.y / xc.z);
        let [k1, k2, p1, p2, k3] = cam.dist;
        let r2 = x * x + y * y;
        let rad = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let pu = cam.k[0][0] * xd + cam.k[0][1] * yd + cam.k[0][2];
        let pv = cam.k[1][1] * yd + cam.k[1][2];
        assert!(
            (pu - u).abs() < 1e-3 && (pv - v).abs() < 1e-3,
            "({u},{v}) -> ({pu},{pv})"
        );
    }
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let cam = camera(4, 1000.0, 10.0);
    let (prims, vox) = random_scene(1, 2, 2, 1.0);
    let opts = MarchOptions::default();
    let msg = |pose: &HeadPose, prims: &[Primitive], vox: &[f32], bg: &Background| {
        let vol = Volume {
            primitives: prims,
            voxels: vox,
            m: 2,
        };
        render(&cam, pose, &vol, bg, &opts).unwrap_err().to_string()
    };
    let bg = Background::Black;
    let nan_pose = HeadPose {
        translation: Vec3::new(f32::NAN, 0.0, 0.0),
        ..HeadPose::IDENTITY
    };
    assert!(msg(&nan_pose, &prims, &vox, &bg).contains("head pose"));
    let mut p = prims.clone();
    p[1].scale.y = 0.0;
    assert!(msg(&HeadPose::IDENTITY, &p, &vox, &bg).contains("primitive 1: scale"));
    let mut p = prims.clone();
    p[0].position.x = f32::INFINITY;
    assert!(msg(&HeadPose::IDENTITY, &p, &vox, &bg).contains("primitive 0"));
    assert!(msg(&HeadPose::IDENTITY, &prims, &vox[1..], &bg).contains("expected n_prim * m^3 * 4"));
    let mut v = vox.clone();
    v[4 * 9 + 3] = -1.0;
    let m = msg(&HeadPose::IDENTITY, &prims, &v, &bg);
    assert!(m.contains("primitive 1, voxel 1, channel alpha"), "{m}");
    let small = vec![0.0; 5];
    assert!(
        msg(
            &HeadPose::IDENTITY,
            &prims,
            &vox,
            &Background::Image(&small)
        )
        .contains("background image")
    );
    let vol = Volume {
        primitives: &prims,
        voxels: &vox,
        m: 2,
    };
    let e = backward(
        &cam,
        &HeadPose::IDENTITY,
        &vol,
        &opts,
        &[0.0; 3],
        &[0.0; 16],
    )
    .unwrap_err();
    assert!(e.to_string().contains("gradients"), "{e}");
}

// ---------- backward ----------

struct GradCase {
    cam: Camera,
    pose: HeadPose,
    prims: Vec<Primitive>,
    vox: Vec<f32>,
    m: usize,
    g_rgb: Vec<f32>,
    g_a: Vec<f32>,
}

/// A small random scene on which the marched function is smooth almost
/// everywhere: boxes well inside the model cube, and zero alpha on the outer
/// layer of voxels, so that alpha falls continuously to zero at each box's
/// faces (MVP's fade alone leaves a jump of `exp(-8)` there, which central
/// differences would pick up whenever a sample crosses a face).
fn grad_case(seed: u64, sigma: f32) -> GradCase {
    let m = 4;
    let (mut prims, mut vox) = random_scene(seed, 4, m, sigma);
    for p in &mut prims {
        p.position *= 0.8;
        p.scale += Vec3::ONE;
    }
    for (i, v) in vox.chunks_mut(4).enumerate() {
        let (x, y, z) = (i % m, (i / m) % m, (i / (m * m)) % m);
        if [x, y, z].iter().any(|&c| c == 0 || c == m - 1) {
            v[3] = 0.0;
        }
    }
    let cam = camera(20, 1000.0, 40.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    let n = 400;
    GradCase {
        cam,
        pose: HeadPose {
            rotation: rodrigues(Vec3::new(0.2, 0.1, -0.1)),
            translation: Vec3::new(5.0, 3.0, -4.0),
        },
        prims,
        vox,
        m,
        g_rgb: (0..3 * n).map(|_| rng.random::<f32>() - 0.5).collect(),
        g_a: (0..n).map(|_| rng.random::<f32>() - 0.5).collect(),
    }
}

impl GradCase {
    fn loss64(&self, prims: &[P64], vox: &[f64]) -> f64 {
        let b = brute(
            &camera_rays(&self.cam),
            &self.pose,
            prims,
            vox,
            self.m,
            DEFAULT_DT as f64,
            256.0,
        );
        let mut l = 0.0;
        for i in 0..b.alpha.len() {
            l += self.g_a[i] as f64 * b.alpha[i];
            for c in 0..3 {
                l += self.g_rgb[3 * i + c] as f64 * b.rgb[i][c];
            }
        }
        l
    }

    fn analytic(&self) -> Gradients {
        let vol = Volume {
            primitives: &self.prims,
            voxels: &self.vox,
            m: self.m,
        };
        backward(
            &self.cam,
            &self.pose,
            &vol,
            &MarchOptions::default(),
            &self.g_rgb,
            &self.g_a,
        )
        .unwrap()
    }

    /// Central difference of the f64 loss along one parameter, set by `f`.
    fn fd(&self, h: f64, f: impl Fn(&mut Vec<P64>, &mut Vec<f64>, f64)) -> f64 {
        let base_p: Vec<P64> = self.prims.iter().map(p64).collect();
        let base_v: Vec<f64> = self.vox.iter().map(|&x| x as f64).collect();
        let mut lp = [0.0; 2];
        for (k, s) in [1.0, -1.0].iter().enumerate() {
            let (mut p, mut v) = (base_p.clone(), base_v.clone());
            f(&mut p, &mut v, s * h);
            lp[k] = self.loss64(&p, &v);
        }
        (lp[0] - lp[1]) / (2.0 * h)
    }
}

/// Relative error of analytic vs finite differences, relative to
/// `max(|fd|, 5% of the largest |fd| of that kind)`.
fn check(kind: &str, pairs: &[(f64, f64)]) {
    let scale = pairs.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
    assert!(scale > 1e-6, "{kind}: all gradients vanish");
    let mut worst = 0.0f64;
    for (i, &(an, fd)) in pairs.iter().enumerate() {
        let rel = (an - fd).abs() / fd.abs().max(0.05 * scale);
        assert!(
            rel < 1e-3,
            "{kind} [{i}]: analytic {an} vs finite difference {fd} (rel {rel:.2e})"
        );
        worst = worst.max(rel);
    }
    eprintln!(
        "{kind}: {} checked, worst relative error {worst:.2e}",
        pairs.len()
    );
}

/// Finite-difference step for positions, rotation entries and scales. Small,
/// because trilinear interpolation is only piecewise smooth: with larger steps
/// some samples straddle a voxel-centre plane (a kink) and the difference
/// quotient drifts by ~1e-3 on the saturated scene; f64 keeps roundoff at this
/// step near 1e-7.
const H_TRANSFORM: f64 = 1e-7;

fn cases() -> Vec<(GradCase, bool)> {
    // (scene, expect saturated rays)
    vec![(grad_case(21, 0.5), false), (grad_case(22, 25.0), true)]
}

#[test]
fn gradient_voxels_match_finite_differences() {
    for (case, sat) in cases() {
        let g = case.analytic();
        assert_eq!(g.stats.rays_saturated > 0, sat);
        // The voxels with the largest gradients plus some others, every channel.
        let mut idx: Vec<usize> = (0..case.vox.len()).collect();
        idx.sort_by(|&a, &b| g.voxels[b].abs().total_cmp(&g.voxels[a].abs()));
        let mut pick: Vec<usize> = idx[..24].to_vec();
        pick.extend(idx.iter().step_by(13).take(24));
        let pairs: Vec<(f64, f64)> = pick
            .iter()
            .map(|&i| (g.voxels[i] as f64, case.fd(1e-4, |_, v, d| v[i] += d)))
            .collect();
        check(&format!("voxels (saturated {sat})"), &pairs);
        let alpha_picked = pick
            .iter()
            .filter(|&&i| i % 4 == 3 && g.voxels[i] != 0.0)
            .count();
        assert!(alpha_picked > 3);
    }
}

#[test]
fn gradient_positions_match_finite_differences() {
    for (case, sat) in cases() {
        let g = case.analytic();
        let mut pairs = vec![];
        for p in 0..case.prims.len() {
            for k in 0..3 {
                pairs.push((
                    g.position[p][k] as f64,
                    case.fd(H_TRANSFORM, |ps, _, d| ps[p].pos[k] += d),
                ));
            }
        }
        check(&format!("position (saturated {sat})"), &pairs);
    }
}

#[test]
fn gradient_rotations_match_finite_differences() {
    for (case, sat) in cases() {
        let g = case.analytic();
        let mut pairs = vec![];
        for p in 0..case.prims.len() {
            for col in 0..3 {
                for row in 0..3 {
                    let an = g.rotation[p].col(col)[row] as f64;
                    pairs.push((
                        an,
                        case.fd(H_TRANSFORM, |ps, _, d| ps[p].rot.col_mut(col)[row] += d),
                    ));
                }
            }
        }
        check(&format!("rotation (saturated {sat})"), &pairs);
    }
}

#[test]
fn gradient_scales_match_finite_differences() {
    for (case, sat) in cases() {
        let g = case.analytic();
        let mut pairs = vec![];
        for p in 0..case.prims.len() {
            for k in 0..3 {
                pairs.push((
                    g.scale[p][k] as f64,
                    case.fd(H_TRANSFORM, |ps, _, d| ps[p].scale[k] += d),
                ));
            }
        }
        check(&format!("scale (saturated {sat})"), &pairs);
    }
}

#[test]
fn composite_backward_matches_the_image_formula() {
    let bg = [0.3f32, 0.5, 0.7];
    let gi = vec![0.1f32, -0.2, 0.4, 1.0, 0.0, 2.0];
    let (gr, ga) = composite_backward(&gi, &Background::Color(bg)).unwrap();
    assert_eq!(gr, gi);
    assert!((ga[0] - -(0.1 * 0.3 - 0.2 * 0.5 + 0.4 * 0.7)).abs() < 1e-6);
    assert!((ga[1] - -(0.3 + 2.0 * 0.7)).abs() < 1e-6);
}

#[test]
fn rodrigues_backward_matches_finite_differences() {
    let g = Mat3::from_cols_array(&[0.3, -0.1, 0.7, 0.2, 0.5, -0.4, 0.9, 0.1, -0.6]);
    let dot = |a: Mat3| (0..3).map(|c| a.col(c).dot(g.col(c))).sum::<f32>();
    for v in [
        Vec3::ZERO,
        Vec3::new(0.3, -0.2, 0.5),
        Vec3::new(1.5, 0.4, -2.0),
    ] {
        let an = rodrigues_backward(v, g);
        for k in 0..3 {
            let h = 1e-3;
            let mut vp = v;
            vp[k] += h;
            let mut vm = v;
            vm[k] -= h;
            let fd = (dot(rodrigues(vp)) - dot(rodrigues(vm))) / (2.0 * h);
            assert!(
                (an[k] - fd).abs() < 1e-3,
                "v {v:?} k {k}: {} vs {fd}",
                an[k]
            );
        }
    }
}
