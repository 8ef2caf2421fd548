//! Spherical-harmonic lighting in DPR's convention, and its conversion to a
//! light vector by non-negative least squares.
//!
//! DPR (Zhou et al. 2019) describes lighting with 9 coefficients in the order
//! `[1, y, z, x, yx, yz, 3z^2-1, xz, x^2-y^2]` with the orthonormal constants
//! below, for one grey channel, and folds the Lambertian factors
//! `pi [1, 2/3, 1/4]` into its shading basis; the coefficients themselves are
//! therefore those of the radiance, `L(w) = sum_k c_k Y_k(w)`.
//!
//! DPR's frame is that of its sphere renderings: x to the viewer's right, z up,
//! y away from the viewer. With the subject facing world +z (the project's
//! convention), DPR's `(x, y, z)` is world `(x, -z, y)`.

use crate::{Error, Result};
use glam::DVec3;
use std::f64::consts::PI;

/// DPR's 9 basis functions at a unit direction given in DPR's frame.
pub fn dpr_basis(n: DVec3) -> [f64; 9] {
    let c0 = 0.5 / PI.sqrt();
    let c1 = 3f64.sqrt() / (2.0 * PI.sqrt());
    let c2 = 15f64.sqrt() / (2.0 * PI.sqrt());
    let c3 = 5f64.sqrt() / (4.0 * PI.sqrt());
    let c4 = 15f64.sqrt() / (4.0 * PI.sqrt());
    let (x, y, z) = (n.x, n.y, n.z);
    [
        c0,
        c1 * y,
        c1 * z,
        c1 * x,
        c2 * y * x,
        c2 * y * z,
        c3 * (3.0 * z * z - 1.0),
        c2 * x * z,
        c4 * (x * x - y * y),
    ]
}

/// A world direction (y up, subject facing +z) in DPR's frame.
pub fn world_to_dpr(d: DVec3) -> DVec3 {
    DVec3::new(d.x, -d.z, d.y)
}

/// Radiance of DPR lighting `coeffs` in world direction `d` (may be negative:
/// 9 coefficients cannot describe every non-negative function).
pub fn radiance(coeffs: &[f64; 9], d: DVec3) -> f64 {
    let b = dpr_basis(world_to_dpr(d.normalize()));
    b.iter().zip(coeffs).map(|(b, c)| b * c).sum()
}

/// Light vector (one grey intensity per light, rig order) that reproduces DPR
/// lighting `coeffs`.
///
/// A light stands for the mean radiance of its cell of solid angle `omega_i`,
/// so the light set's SH moments are `m = A l` with `A_ki = omega_i Y_k(d_i)`.
/// The result is the non-negative least-squares fit of the 9 moments,
/// regularised towards the radiance sampled at each light,
/// `l0_i = max(0, L(d_i))`:
///
/// `minimise |A l - c|^2 / eps + |l - l0|^2  subject to  l >= 0`
///
/// with `eps` a millionth of the mean of `A A^T`'s diagonal, so the moments are
/// matched as closely as non-negativity allows and, among the many light
/// vectors with those moments, the one nearest the sampled radiance is taken.
/// Its solution is `l = max(0, l0 + A^T mu)` for the 9 multipliers `mu` that
/// solve `eps mu + A max(0, l0 + A^T mu) = c`; that monotone 9-dimensional
/// equation is solved by a damped semismooth Newton method. An intensity
/// that does not fit a finite `f32` is an error.
pub fn sh_to_light_vector(
    coeffs: &[f64; 9],
    directions: &[DVec3],
    solid_angles: &[f64],
) -> Result<Vec<f32>> {
    let n = directions.len();
    if n == 0 || solid_angles.len() != n {
        return Err(Error::invalid(format!(
            "SH conversion needs one solid angle per light: {} lights, {} solid angles",
            n,
            solid_angles.len()
        )));
    }
    if let Some(k) = coeffs.iter().position(|c| !c.is_finite()) {
        return Err(Error::invalid(format!(
            "SH coefficient {k} is not finite ({})",
            coeffs[k]
        )));
    }
    let a: Vec<[f64; 9]> = directions
        .iter()
        .zip(solid_angles)
        .map(|(d, w)| dpr_basis(world_to_dpr(d.normalize())).map(|b| b * w))
        .collect();
    let l0: Vec<f64> = directions
        .iter()
        .map(|d| radiance(coeffs, *d).max(0.0))
        .collect();
    let diag: f64 = a
        .iter()
        .map(|r| r.iter().map(|v| v * v).sum::<f64>())
        .sum::<f64>()
        / 9.0;
    let eps = 1e-6 * diag.max(f64::MIN_POSITIVE);
    let lights = |mu: &[f64; 9]| -> Vec<f64> {
        a.iter()
            .zip(&l0)
            .map(|(r, l0)| (l0 + (0..9).map(|k| r[k] * mu[k]).sum::<f64>()).max(0.0))
            .collect()
    };
    // phi is the convex function whose gradient is the equation's residual.
    let phi = |mu: &[f64; 9], l: &[f64]| -> f64 {
        0.5 * eps * mu.iter().map(|m| m * m).sum::<f64>()
            + 0.5 * l.iter().map(|v| v * v).sum::<f64>()
            - mu.iter().zip(coeffs).map(|(m, c)| m * c).sum::<f64>()
    };
    let residual = |mu: &[f64; 9], l: &[f64]| -> [f64; 9] {
        let mut f = [0.0; 9];
        for k in 0..9 {
            f[k] = eps * mu[k] + a.iter().zip(l).map(|(r, l)| r[k] * l).sum::<f64>() - coeffs[k];
        }
        f
    };
    let tol = 1e-12 * coeffs.iter().fold(diag.sqrt(), |m, c| m.max(c.abs()));
    let mut mu = [0.0f64; 9];
    let mut l = lights(&mu);
    for _ in 0..200 {
        let f = residual(&mu, &l);
        if f.iter().all(|v| v.abs() <= tol) {
            break;
        }
        let mut jac = [[0.0f64; 9]; 9];
        for (r, li) in a.iter().zip(&l) {
            if *li > 0.0 {
                for p in 0..9 {
                    for q in 0..9 {
                        jac[p][q] += r[p] * r[q];
                    }
                }
            }
        }
        for (p, row) in jac.iter_mut().enumerate() {
            row[p] += eps;
        }
        let step = solve_spd(jac, f.map(|v| -v));
        let base = phi(&mu, &l);
        let slope: f64 = step.iter().zip(&f).map(|(s, f)| s * f).sum();
        let mut t = 1.0;
        loop {
            let trial: [f64; 9] = std::array::from_fn(|k| mu[k] + t * step[k]);
            let lt = lights(&trial);
            if phi(&trial, &lt) <= base + 1e-4 * t * slope || t < 1e-10 {
                mu = trial;
                l = lt;
                break;
            }
            t *= 0.5;
        }
    }
    let out: Vec<f32> = l.iter().map(|v| *v as f32).collect();
    if let Some(k) = out.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(format!(
            "SH conversion: light {k}'s intensity {:e} overflows a 32-bit float; the coefficients are too large",
            l[k]
        )));
    }
    Ok(out)
}

/// Solves `m x = b` for a symmetric positive definite 9x9 `m` (Cholesky).
fn solve_spd(mut m: [[f64; 9]; 9], mut b: [f64; 9]) -> [f64; 9] {
    for j in 0..9 {
        let d = (m[j][j] - (0..j).map(|k| m[j][k] * m[j][k]).sum::<f64>())
            .max(f64::MIN_POSITIVE)
            .sqrt();
        m[j][j] = d;
        for i in j + 1..9 {
            m[i][j] = (m[i][j] - (0..j).map(|k| m[i][k] * m[j][k]).sum::<f64>()) / d;
        }
    }
    for i in 0..9 {
        b[i] = (b[i] - (0..i).map(|k| m[i][k] * b[k]).sum::<f64>()) / m[i][i];
    }
    for i in (0..9).rev() {
        b[i] = (b[i] - (i + 1..9).map(|k| m[k][i] * b[k]).sum::<f64>()) / m[i][i];
    }
    b
}

/// SH moments `m_k = sum_i omega_i Y_k(d_i) l_i` of a light vector: what a
/// light set reproduces of DPR lighting.
pub fn light_vector_moments(light: &[f32], directions: &[DVec3], solid_angles: &[f64]) -> [f64; 9] {
    let mut m = [0.0; 9];
    for ((l, d), w) in light.iter().zip(directions).zip(solid_angles) {
        let b = dpr_basis(world_to_dpr(d.normalize()));
        for k in 0..9 {
            m[k] += *l as f64 * w * b[k];
        }
    }
    m
}
