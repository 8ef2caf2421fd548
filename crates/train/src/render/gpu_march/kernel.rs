//! The march's CubeCL kernels: one source for wgpu (Vulkan, Metal, DX12) and
//! CUDA. They follow `travatar_core::raymarch` (the definition of the math,
//! which the tests compare them with) step for step:
//!
//! - [`prepare_kernel`] writes each primitive's local map `y = a x + b`, its
//!   parameters and its model-space box (the core's `bvh::aabb`, inflated the
//!   same way) into the scene buffer, at the leaf of the fixed-order tree.
//! - [`tree_level_kernel`] makes one level of the tree: each node's box is the
//!   union of its two children's (MVP's fixed-order BVH, rebuilt every step).
//! - [`march_kernel`] marches one ray per unit: it gathers up to `cap`
//!   candidate boxes from the tree, steps on the grid `t = k dt` with the
//!   core's empty-stretch skip, accumulates the primitives whose box holds
//!   the sample in increasing primitive index ([`travatar_core::raymarch::Accum::step`]'s
//!   rule) and stops at saturation. With `grad` it re-marches the ray and
//!   adds the gradients of voxels and primitives atomically.
//!
//! **No candidate is dropped silently.** When a ray crosses more than `cap`
//! boxes, the gather keeps the `cap` with the smallest entry `t` and notes
//! the smallest entry of those it left out (`t_cut`). Every sample before
//! `t_cut` has all its boxes in the list, so the march is exact there; at
//! `t_cut` the ray gathers again from `t_cut` on (a window), until it
//! saturates or leaves the cube. The windows past the first are counted per
//! ray. Only when more than `cap` boxes hold one point (no window can make
//! progress) does the ray march on with the boxes it has, and that ray is
//! counted as having dropped candidates.
//!
//! # Buffers
//!
//! - scene (`f32`): `[2 L][6]` node boxes (`lo`, `hi`; node 1 the root, node
//!   `i`'s children `2i`, `2i + 1`, leaves `L..2L`), then per primitive
//!   [`PRIM_FLOATS`]: `a` (row-major), `b`, position, rotation (row-major),
//!   scale.
//! - rays (`f32`, `RAY_FLOATS` per ray): model-space origin, direction, the
//!   cube's entry and exit `t` (entry > exit: the ray misses), then the
//!   forward's saturation record (the saturating sample's RGB and 1, or
//!   zeros), then in the backward pass `dL/d(rgb, alpha)`.
//! - out (`f32`, 4 per ray): premultiplied RGB and alpha (forward only).
//! - stats (`f32`, 3 per ray): candidates gathered, windows past the first,
//!   1 when candidates were dropped.

use cubecl::prelude::*;

/// Floats per primitive in the scene buffer.
pub const PRIM_FLOATS: usize = 27;
/// Floats per node box in the scene buffer.
pub const NODE_FLOATS: usize = 6;
/// Floats per ray in the forward pass (ray, bounds, saturation record).
pub const RAY_FLOATS: usize = 12;
/// Floats per ray in the backward pass (the forward's, then the gradient).
pub const RAY_GRAD_FLOATS: usize = 16;
/// Floats per ray of the stats.
pub const STAT_FLOATS: usize = 3;
/// The bound of an empty box (finite: WGSL has no infinity literal).
const EMPTY: f32 = 1.0e30;
/// Depth of the traversal stack (a tree over up to 2^31 leaves).
const STACK: usize = 64;

/// The primitive at leaf `i`: on a `grid x grid` UV layout (grid a power of
/// two) the Morton order, so that a subtree is a square patch of the face;
/// the index order otherwise (`grid = 0`).
#[cube]
pub fn leaf_prim(i: u32, grid: u32) -> u32 {
    let mut p = i;
    if grid > 0 {
        let mut col = 0u32;
        let mut row = 0u32;
        for b in 0..16u32 {
            col |= ((i >> (2 * b)) & 1) << b;
            row |= ((i >> (2 * b + 1)) & 1) << b;
        }
        p = row * grid + col;
    }
    p
}

/// `1 / d`, or `±1e30` for a near-zero `d` (the core's `safe_recip`).
#[cube]
fn safe_recip(d: f32) -> f32 {
    let mut r = 1.0f32 / d;
    if d.abs() < 1.0e-30f32 {
        r = 1.0e30f32;
        if d < 0.0f32 {
            r = -1.0e30f32;
        }
    }
    r
}

/// Writes leaf `i`'s box and its primitive's parameters (one unit per leaf).
#[cube(launch)]
pub fn prepare_kernel(
    position: &Tensor<f32>,
    rotation: &Tensor<f32>,
    scale: &Tensor<f32>,
    scene: &mut Tensor<f32>,
    n_prim: u32,
    n_leaves: u32,
    grid: u32,
) {
    let i = ABSOLUTE_POS as u32;
    if i >= n_leaves {
        terminate!();
    }
    let node = ((n_leaves + i) as usize) * NODE_FLOATS;
    let p = leaf_prim(i, grid);
    if p >= n_prim {
        for c in 0..3usize {
            scene[node + c] = EMPTY;
            scene[node + 3 + c] = -EMPTY;
        }
    } else {
        let pi = p as usize;
        let px = position[3 * pi];
        let py = position[3 * pi + 1];
        let pz = position[3 * pi + 2];
        let sx = scale[3 * pi];
        let sy = scale[3 * pi + 1];
        let sz = scale[3 * pi + 2];
        let r0 = rotation[9 * pi];
        let r1 = rotation[9 * pi + 1];
        let r2 = rotation[9 * pi + 2];
        let r3 = rotation[9 * pi + 3];
        let r4 = rotation[9 * pi + 4];
        let r5 = rotation[9 * pi + 5];
        let r6 = rotation[9 * pi + 6];
        let r7 = rotation[9 * pi + 7];
        let r8 = rotation[9 * pi + 8];
        // a = diag(scale) R^T: a[i][j] = s_i R[j][i].
        let a00 = sx * r0;
        let a01 = sx * r3;
        let a02 = sx * r6;
        let a10 = sy * r1;
        let a11 = sy * r4;
        let a12 = sy * r7;
        let a20 = sz * r2;
        let a21 = sz * r5;
        let a22 = sz * r8;
        let o = (n_leaves as usize) * 2 * NODE_FLOATS + pi * PRIM_FLOATS;
        scene[o] = a00;
        scene[o + 1] = a01;
        scene[o + 2] = a02;
        scene[o + 3] = a10;
        scene[o + 4] = a11;
        scene[o + 5] = a12;
        scene[o + 6] = a20;
        scene[o + 7] = a21;
        scene[o + 8] = a22;
        // b = -(a position), in glam's order of a matrix-vector product.
        scene[o + 9] = -((a00 * px + a01 * py) + a02 * pz);
        scene[o + 10] = -((a10 * px + a11 * py) + a12 * pz);
        scene[o + 11] = -((a20 * px + a21 * py) + a22 * pz);
        scene[o + 12] = px;
        scene[o + 13] = py;
        scene[o + 14] = pz;
        scene[o + 15] = r0;
        scene[o + 16] = r1;
        scene[o + 17] = r2;
        scene[o + 18] = r3;
        scene[o + 19] = r4;
        scene[o + 20] = r5;
        scene[o + 21] = r6;
        scene[o + 22] = r7;
        scene[o + 23] = r8;
        scene[o + 24] = sx;
        scene[o + 25] = sy;
        scene[o + 26] = sz;
        // The box: the columns of a^-1 = R diag(1 / scale), summed in
        // absolute value, inflated as the core's bvh::aabb does.
        let hx = (r0.abs() / sx + r1.abs() / sy) + r2.abs() / sz;
        let hy = (r3.abs() / sx + r4.abs() / sy) + r5.abs() / sz;
        let hz = (r6.abs() / sx + r7.abs() / sy) + r8.abs() / sz;
        let k = 1.0f32 + 1.0e-5;
        let hx = hx * k + 1.0e-6;
        let hy = hy * k + 1.0e-6;
        let hz = hz * k + 1.0e-6;
        scene[node] = px - hx;
        scene[node + 1] = py - hy;
        scene[node + 2] = pz - hz;
        scene[node + 3] = px + hx;
        scene[node + 4] = py + hy;
        scene[node + 5] = pz + hz;
    }
}

/// The nodes `first..2 first` of the tree: each the union of its children
/// (one unit per node).
#[cube(launch)]
pub fn tree_level_kernel(scene: &mut Tensor<f32>, first: u32) {
    let j = ABSOLUTE_POS as u32;
    if j >= first {
        terminate!();
    }
    let node = (first + j) as usize;
    let o = node * NODE_FLOATS;
    let l = 2 * node * NODE_FLOATS;
    let r = l + NODE_FLOATS;
    for c in 0..3usize {
        scene[o + c] = scene[l + c].min(scene[r + c]);
        scene[o + 3 + c] = scene[l + 3 + c].max(scene[r + 3 + c]);
    }
}

/// Marches one ray per unit (see the module docs); `grad` selects the
/// backward pass, whose gradients are added to `g_vox` (the voxels' layout)
/// and `g_prim` (15 per primitive: position, rotation row-major, scale)
/// through `A`.
#[cube(launch)]
pub fn march_kernel(
    rays: &mut Tensor<f32>,
    scene: &Tensor<f32>,
    voxels: &Tensor<f32>,
    out: &mut Tensor<f32>,
    stats: &mut Tensor<f32>,
    g_vox: &mut Tensor<Atomic<f32>>,
    g_prim: &mut Tensor<Atomic<f32>>,
    n_rays: u32,
    n_leaves: u32,
    grid: u32,
    m: u32,
    dt: f32,
    #[comptime] cap: usize,
    #[comptime] grad: bool,
) {
    let ray = ABSOLUTE_POS;
    if ray >= n_rays as usize {
        terminate!();
    }
    let stride = if grad { RAY_GRAD_FLOATS } else { RAY_FLOATS };
    let ro = ray * stride;
    let ox = rays[ro];
    let oy = rays[ro + 1];
    let oz = rays[ro + 2];
    let dx = rays[ro + 3];
    let dy = rays[ro + 4];
    let dz = rays[ro + 5];
    let t0 = rays[ro + 6];
    let t1 = rays[ro + 7];
    let ix = safe_recip(dx);
    let iy = safe_recip(dy);
    let iz = safe_recip(dz);

    // The backward pass's upstream gradient and the forward's saturation.
    let mut gr = 0.0f32;
    let mut gg = 0.0f32;
    let mut gb = 0.0f32;
    let mut ga = 0.0f32;
    let mut base = 0.0f32;
    if grad {
        gr = rays[ro + 12];
        gg = rays[ro + 13];
        gb = rays[ro + 14];
        ga = rays[ro + 15];
        if rays[ro + 11] > 0.5 {
            base = (gr * rays[ro + 8] + gg * rays[ro + 9]) + gb * rays[ro + 10] + ga;
        }
    }
    let skip = grad && gr == 0.0 && gg == 0.0 && gb == 0.0 && ga == 0.0;

    let mut acc_r = 0.0f32;
    let mut acc_g = 0.0f32;
    let mut acc_b = 0.0f32;
    let mut acc_a = 0.0f32;
    let mut sat_r = 0.0f32;
    let mut sat_g = 0.0f32;
    let mut sat_b = 0.0f32;
    let mut saturated = false;
    let mut gathered = 0u32;
    let mut windows = 0u32;
    let mut dropped = 0u32;

    let mut c_tin = Array::<f32>::new(cap);
    let mut c_tout = Array::<f32>::new(cap);
    let mut c_prim = Array::<u32>::new(cap);
    let mut stack = Array::<u32>::new(STACK);
    let prim_base = (n_leaves as usize) * 2 * NODE_FLOATS;
    let mf = f32::cast_from(m);
    let hi = f32::cast_from(m - 1);
    let half = 0.5 * mf;

    let mut done = t0 > t1 || skip;
    let mut t_start = t0;
    let mut k = 0.0f32;
    let mut have_k = false;
    while !done {
        // Gather the boxes the ray crosses in [t_start, t1], at most `cap`.
        let mut count = 0usize;
        let mut t_cut = EMPTY.runtime();
        stack[0] = 1u32;
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let node = stack[top];
            let nb = (node as usize) * NODE_FLOATS;
            let lx = scene[nb];
            let hx = scene[nb + 3];
            if lx <= hx {
                let ax = (lx - ox) * ix;
                let bx = (hx - ox) * ix;
                let ay = (scene[nb + 1] - oy) * iy;
                let by = (scene[nb + 4] - oy) * iy;
                let az = (scene[nb + 2] - oz) * iz;
                let bz = (scene[nb + 5] - oz) * iz;
                let a = ax.min(bx).max(ay.min(by)).max(az.min(bz));
                let b = ax.max(bx).min(ay.max(by)).min(az.max(bz));
                if a <= b {
                    if node >= n_leaves {
                        let a2 = a.max(t_start);
                        let b2 = b.min(t1);
                        if a2 <= b2 {
                            let p = leaf_prim(node - n_leaves, grid);
                            if count < cap {
                                c_tin[count] = a2;
                                c_tout[count] = b2;
                                c_prim[count] = p;
                                count += 1;
                            } else {
                                // Full: keep the smallest entries.
                                let mut far = 0usize;
                                let mut far_t = c_tin[0];
                                for q in 1..cap {
                                    if c_tin[q] > far_t {
                                        far_t = c_tin[q];
                                        far = q;
                                    }
                                }
                                if a2 < far_t {
                                    t_cut = t_cut.min(far_t);
                                    c_tin[far] = a2;
                                    c_tout[far] = b2;
                                    c_prim[far] = p;
                                } else {
                                    t_cut = t_cut.min(a2);
                                }
                            }
                        }
                    } else if a <= t1 && b >= t_start {
                        stack[top] = 2 * node;
                        stack[top + 1] = 2 * node + 1;
                        top += 2;
                    }
                }
            }
        }
        gathered += count as u32;
        windows += 1;
        if t_cut <= t_start {
            // More than `cap` boxes hold one point: march with these.
            t_cut = EMPTY.runtime();
            dropped = 1;
        }
        if count == 0 {
            done = true;
        } else {
            // Increasing primitive index, the order samples accumulate in.
            for i in 1..count {
                let kt = c_tin[i];
                let ko = c_tout[i];
                let kp = c_prim[i];
                let mut j = i;
                loop {
                    if j == 0 {
                        break;
                    }
                    if c_prim[j - 1] <= kp {
                        break;
                    }
                    c_tin[j] = c_tin[j - 1];
                    c_tout[j] = c_tout[j - 1];
                    c_prim[j] = c_prim[j - 1];
                    j -= 1;
                }
                c_tin[j] = kt;
                c_tout[j] = ko;
                c_prim[j] = kp;
            }
            if !have_k {
                let mut first = EMPTY.runtime();
                for q in 0..count {
                    first = first.min(c_tin[q]);
                }
                k = (first / dt).ceil();
                have_k = true;
            }
            let mut window_done = false;
            while !window_done {
                let t = k * dt;
                if t > t1 {
                    window_done = true;
                    done = true;
                } else if t >= t_cut {
                    window_done = true;
                } else {
                    let xx = ox + dx * t;
                    let xy = oy + dy * t;
                    let xz = oz + dz * t;
                    let mut any = false;
                    let mut next = EMPTY.runtime();
                    for q in 0..count {
                        let tin = c_tin[q];
                        if tin <= t && c_tout[q] >= t {
                            any = true;
                            if !saturated {
                                let p = c_prim[q] as usize;
                                let o = prim_base + p * PRIM_FLOATS;
                                let y0 = (scene[o] * xx + scene[o + 1] * xy)
                                    + scene[o + 2] * xz
                                    + scene[o + 9];
                                let y1 = (scene[o + 3] * xx + scene[o + 4] * xy)
                                    + scene[o + 5] * xz
                                    + scene[o + 10];
                                let y2 = (scene[o + 6] * xx + scene[o + 7] * xy)
                                    + scene[o + 8] * xz
                                    + scene[o + 11];
                                if y0.abs().max(y1.abs()).max(y2.abs()) < 1.0 {
                                    // Trilinear corners, clamp to edge.
                                    let f0 = (y0 + 1.0) * 0.5 * mf - 0.5;
                                    let f1 = (y1 + 1.0) * 0.5 * mf - 0.5;
                                    let f2 = (y2 + 1.0) * 0.5 * mf - 0.5;
                                    let c0 = f0.max(0.0).min(hi);
                                    let c1 = f1.max(0.0).min(hi);
                                    let c2 = f2.max(0.0).min(hi);
                                    let l0 = u32::cast_from(c0).min(m - 1);
                                    let l1 = u32::cast_from(c1).min(m - 1);
                                    let l2 = u32::cast_from(c2).min(m - 1);
                                    let u0 = (l0 + 1).min(m - 1);
                                    let u1 = (l1 + 1).min(m - 1);
                                    let u2 = (l2 + 1).min(m - 1);
                                    let fx = c0 - f32::cast_from(l0);
                                    let fy = c1 - f32::cast_from(l1);
                                    let fz = c2 - f32::cast_from(l2);
                                    let gx = 1.0 - fx;
                                    let gy = 1.0 - fy;
                                    let gz = 1.0 - fz;
                                    let mut s = Array::<f32>::new(4usize);
                                    let mut d0 = Array::<f32>::new(4usize);
                                    let mut d1 = Array::<f32>::new(4usize);
                                    let mut d2 = Array::<f32>::new(4usize);
                                    for ch in 0..4usize {
                                        s[ch] = 0.0;
                                        d0[ch] = 0.0;
                                        d1[ch] = 0.0;
                                        d2[ch] = 0.0;
                                    }
                                    let mut offs = Array::<u32>::new(8usize);
                                    let mut wts = Array::<f32>::new(8usize);
                                    for c in 0..8u32 {
                                        let vx = if (c & 1) == 0 { l0 } else { u0 };
                                        let vy = if (c & 2) == 0 { l1 } else { u1 };
                                        let vz = if (c & 4) == 0 { l2 } else { u2 };
                                        let wx = if (c & 1) == 0 { gx } else { fx };
                                        let wy = if (c & 2) == 0 { gy } else { fy };
                                        let wz = if (c & 4) == 0 { gz } else { fz };
                                        let sx = if (c & 1) == 0 { -1.0f32 } else { 1.0f32 };
                                        let sy = if (c & 2) == 0 { -1.0f32 } else { 1.0f32 };
                                        let sz = if (c & 4) == 0 { -1.0f32 } else { 1.0f32 };
                                        let off = (((c_prim[q] * m + vz) * m + vy) * m + vx) * 4;
                                        let w = (wx * wy) * wz;
                                        offs[c as usize] = off;
                                        wts[c as usize] = w;
                                        for ch in 0..4usize {
                                            let v = voxels[off as usize + ch];
                                            s[ch] += v * w;
                                            if grad {
                                                d0[ch] += v * (sx * wy * wz);
                                                d1[ch] += v * (wx * sy * wz);
                                                d2[ch] += v * (wx * wy * sz);
                                            }
                                        }
                                    }
                                    let q0 = y0 * y0;
                                    let q1 = y1 * y1;
                                    let q2 = y2 * y2;
                                    let e0 = (q0 * q0) * (q0 * q0);
                                    let e1 = (q1 * q1) * (q1 * q1);
                                    let e2 = (q2 * q2) * (q2 * q2);
                                    let fade = (-8.0f32 * ((e0 + e1) + e2)).exp();
                                    // Accum::step
                                    let alpha = s[3] * fade;
                                    let new = acc_a + alpha * dt;
                                    let mut c = alpha * dt;
                                    let mut at_sat = false;
                                    if new >= 1.0 {
                                        c = 1.0 - acc_a;
                                        acc_a = 1.0;
                                        at_sat = true;
                                    } else {
                                        acc_a = new;
                                    }
                                    acc_r += s[0] * c;
                                    acc_g += s[1] * c;
                                    acc_b += s[2] * c;
                                    if at_sat {
                                        saturated = true;
                                        sat_r = s[0];
                                        sat_g = s[1];
                                        sat_b = s[2];
                                    }
                                    if grad {
                                        let mut dl_da = 0.0f32;
                                        if !at_sat {
                                            dl_da = (gr * s[0] + gg * s[1]) + gb * s[2] + ga - base;
                                        }
                                        let dl_dalpha = dl_da * dt;
                                        // The voxels: the adjoint of the lookup.
                                        let ar = gr * c;
                                        let ag = gg * c;
                                        let ab = gb * c;
                                        let aa = dl_dalpha * fade;
                                        for cc in 0..8usize {
                                            let off = offs[cc] as usize;
                                            let w = wts[cc];
                                            add_grad(&mut g_vox[off], ar * w);
                                            add_grad(&mut g_vox[off + 1], ag * w);
                                            add_grad(&mut g_vox[off + 2], ab * w);
                                            add_grad(&mut g_vox[off + 3], aa * w);
                                        }
                                        // d lookup / d y: M / 2 inside the clamp range.
                                        let k0 = if f0 > 0.0 && f0 < hi { half } else { 0.0f32 };
                                        let k1 = if f1 > 0.0 && f1 < hi { half } else { 0.0f32 };
                                        let k2 = if f2 > 0.0 && f2 < hi { half } else { 0.0f32 };
                                        // fade_grad: y^7 (-8 * 8 fade)
                                        let fk = -64.0f32 * fade;
                                        let fg0 = (q0 * q0) * q0 * y0 * fk;
                                        let fg1 = (q1 * q1) * q1 * y1 * fk;
                                        let fg2 = (q2 * q2) * q2 * y2 * fk;
                                        let raw = s[3];
                                        let gy0 = dl_dalpha * (fade * (d0[3] * k0) + raw * fg0)
                                            + c * ((gr * d0[0] + gg * d0[1]) + gb * d0[2]) * k0;
                                        let gy1 = dl_dalpha * (fade * (d1[3] * k1) + raw * fg1)
                                            + c * ((gr * d1[0] + gg * d1[1]) + gb * d1[2]) * k1;
                                        let gy2 = dl_dalpha * (fade * (d2[3] * k2) + raw * fg2)
                                            + c * ((gr * d2[0] + gg * d2[1]) + gb * d2[2]) * k2;
                                        // y = s * u, u = R^T q, q = x - position.
                                        let qx = xx - scene[o + 12];
                                        let qy = xy - scene[o + 13];
                                        let qz = xz - scene[o + 14];
                                        let r0 = scene[o + 15];
                                        let r1 = scene[o + 16];
                                        let r2 = scene[o + 17];
                                        let r3 = scene[o + 18];
                                        let r4 = scene[o + 19];
                                        let r5 = scene[o + 20];
                                        let r6 = scene[o + 21];
                                        let r7 = scene[o + 22];
                                        let r8 = scene[o + 23];
                                        let u0 = (r0 * qx + r3 * qy) + r6 * qz;
                                        let u1 = (r1 * qx + r4 * qy) + r7 * qz;
                                        let u2 = (r2 * qx + r5 * qy) + r8 * qz;
                                        let gu0 = scene[o + 24] * gy0;
                                        let gu1 = scene[o + 25] * gy1;
                                        let gu2 = scene[o + 26] * gy2;
                                        let g = p * 15;
                                        add_grad(
                                            &mut g_prim[g],
                                            -((r0 * gu0 + r1 * gu1) + r2 * gu2),
                                        );
                                        add_grad(
                                            &mut g_prim[g + 1],
                                            -((r3 * gu0 + r4 * gu1) + r5 * gu2),
                                        );
                                        add_grad(
                                            &mut g_prim[g + 2],
                                            -((r6 * gu0 + r7 * gu1) + r8 * gu2),
                                        );
                                        add_grad(&mut g_prim[g + 3], qx * gu0);
                                        add_grad(&mut g_prim[g + 4], qx * gu1);
                                        add_grad(&mut g_prim[g + 5], qx * gu2);
                                        add_grad(&mut g_prim[g + 6], qy * gu0);
                                        add_grad(&mut g_prim[g + 7], qy * gu1);
                                        add_grad(&mut g_prim[g + 8], qy * gu2);
                                        add_grad(&mut g_prim[g + 9], qz * gu0);
                                        add_grad(&mut g_prim[g + 10], qz * gu1);
                                        add_grad(&mut g_prim[g + 11], qz * gu2);
                                        add_grad(&mut g_prim[g + 12], gy0 * u0);
                                        add_grad(&mut g_prim[g + 13], gy1 * u1);
                                        add_grad(&mut g_prim[g + 14], gy2 * u2);
                                    }
                                }
                            }
                        } else if tin > t {
                            next = next.min(tin);
                        }
                    }
                    if saturated {
                        window_done = true;
                        done = true;
                    } else if !any {
                        let nx = next.min(t_cut);
                        if nx >= EMPTY {
                            window_done = true;
                            done = true;
                        } else {
                            k = (k + 1.0).max((nx / dt).ceil());
                        }
                    } else {
                        k += 1.0;
                    }
                }
            }
            t_start = t_cut;
        }
    }
    if !grad {
        let oo = ray * 4;
        out[oo] = acc_r;
        out[oo + 1] = acc_g;
        out[oo + 2] = acc_b;
        out[oo + 3] = acc_a;
        rays[ro + 8] = sat_r;
        rays[ro + 9] = sat_g;
        rays[ro + 10] = sat_b;
        rays[ro + 11] = if saturated { 1.0f32 } else { 0.0f32 };
        let so = ray * STAT_FLOATS;
        stats[so] = f32::cast_from(gathered);
        stats[so + 1] = f32::cast_from(windows.max(1) - 1);
        stats[so + 2] = f32::cast_from(dropped);
    }
}

/// Adds `v` to a gradient shared by all rays: the device's own `f32`
/// atomic add (CUDA; Vulkan with `shaderBufferFloat32AtomicAdd`, which
/// `TrainDevice::open` requires).
#[cube]
fn add_grad(slot: &mut Atomic<f32>, v: f32) {
    if v != 0.0 {
        slot.fetch_add(v);
    }
}
