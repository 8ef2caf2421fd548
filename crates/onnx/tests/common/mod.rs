//! Shared by the integration tests: naive reference implementations (f64
//! accumulation) and the per-op test cases (a model, its inputs and the
//! reference outputs). `checker.rs` runs ONNX's checker over every case's
//! model; `ort.rs` runs every case through ONNX Runtime.

#![allow(dead_code, reason = "`checker.rs` and `ort.rs` each use part of it")]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use travatar_onnx::{ConvAttrs, ConvTransposeAttrs, Dim, GemmAttrs, GraphBuilder, Model, Value};

/// A dense row-major f32 tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub dims: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    pub fn new(dims: &[usize], data: Vec<f32>) -> Tensor {
        assert_eq!(dims.iter().product::<usize>(), data.len(), "dims {dims:?}");
        Tensor {
            dims: dims.to_vec(),
            data,
        }
    }

    pub fn random(rng: &mut ChaCha8Rng, dims: &[usize], lo: f32, hi: f32) -> Tensor {
        let n = dims.iter().product();
        Tensor::new(dims, (0..n).map(|_| rng.random_range(lo..hi)).collect())
    }

    pub fn map(&self, f: impl Fn(f64) -> f64) -> Tensor {
        Tensor::new(
            &self.dims,
            self.data.iter().map(|&x| f(x as f64) as f32).collect(),
        )
    }

    pub fn reshape(&self, dims: &[usize]) -> Tensor {
        Tensor::new(dims, self.data.clone())
    }
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn strides(dims: &[usize]) -> Vec<usize> {
    let mut s = vec![1; dims.len()];
    for i in (0..dims.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * dims[i + 1];
    }
    s
}

fn unravel(mut flat: usize, dims: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; dims.len()];
    for i in (0..dims.len()).rev() {
        idx[i] = flat % dims[i];
        flat /= dims[i];
    }
    idx
}

/// Numpy-broadcasting binary op.
pub fn broadcast(a: &Tensor, b: &Tensor, f: impl Fn(f64, f64) -> f64) -> Tensor {
    let rank = a.dims.len().max(b.dims.len());
    let pad = |d: &[usize]| {
        let mut v = vec![1; rank - d.len()];
        v.extend_from_slice(d);
        v
    };
    let (ad, bd) = (pad(&a.dims), pad(&b.dims));
    let od: Vec<usize> = ad
        .iter()
        .zip(&bd)
        .map(|(&x, &y)| {
            assert!(x == y || x == 1 || y == 1, "{ad:?} vs {bd:?}");
            x.max(y)
        })
        .collect();
    let (sa, sb) = (strides(&ad), strides(&bd));
    let n = od.iter().product();
    let data = (0..n)
        .map(|flat| {
            let idx = unravel(flat, &od);
            let ia: usize = (0..rank)
                .map(|k| if ad[k] == 1 { 0 } else { idx[k] * sa[k] })
                .sum();
            let ib: usize = (0..rank)
                .map(|k| if bd[k] == 1 { 0 } else { idx[k] * sb[k] })
                .sum();
            f(a.data[ia] as f64, b.data[ib] as f64) as f32
        })
        .collect();
    Tensor::new(&od, data)
}

/// Gemm: `alpha op(a) op(b) + beta c`, `a [M, K]` (not transposed).
pub fn gemm(
    a: &Tensor,
    b: &Tensor,
    c: Option<&Tensor>,
    alpha: f64,
    beta: f64,
    trans_b: bool,
) -> Tensor {
    let (m, k) = (a.dims[0], a.dims[1]);
    let n = if trans_b { b.dims[0] } else { b.dims[1] };
    let mut out = vec![0f32; m * n];
    for i in 0..m {
        for j in 0..n {
            let mut s = 0f64;
            for p in 0..k {
                let bv = if trans_b {
                    b.data[j * k + p]
                } else {
                    b.data[p * n + j]
                };
                s += a.data[i * k + p] as f64 * bv as f64;
            }
            out[i * n + j] = (alpha * s) as f32;
        }
    }
    let prod = Tensor::new(&[m, n], out);
    match c {
        Some(c) => broadcast(&prod, c, |x, y| x + beta * y),
        None => prod,
    }
}

/// MatMul of `a [.., M, K]` with `b [K, N]` or `b [.., K, N]` (same batch).
pub fn matmul(a: &Tensor, b: &Tensor) -> Tensor {
    let r = a.dims.len();
    let (m, k) = (a.dims[r - 2], a.dims[r - 1]);
    let n = *b.dims.last().unwrap();
    assert_eq!(b.dims[b.dims.len() - 2], k);
    let batch: usize = a.dims[..r - 2].iter().product();
    let b_batched = b.dims.len() > 2;
    let mut out = Vec::with_capacity(batch * m * n);
    for bt in 0..batch {
        let ao = bt * m * k;
        let bo = if b_batched { bt * k * n } else { 0 };
        for i in 0..m {
            for j in 0..n {
                let s: f64 = (0..k)
                    .map(|p| a.data[ao + i * k + p] as f64 * b.data[bo + p * n + j] as f64)
                    .sum();
                out.push(s as f32);
            }
        }
    }
    let mut dims = a.dims[..r - 2].to_vec();
    dims.extend([m, n]);
    Tensor::new(&dims, out)
}

/// 2-D convolution, `x [N, C, H, W]`, `w [M, C/g, kh, kw]`.
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: [usize; 2],
    pad: [usize; 4],
    dil: [usize; 2],
    group: usize,
) -> Tensor {
    let [n, c, h, wd] = x.dims[..] else { panic!() };
    let [m, cg, kh, kw] = w.dims[..] else {
        panic!()
    };
    assert_eq!(cg * group, c);
    let oh = (h + pad[0] + pad[2] - dil[0] * (kh - 1) - 1) / stride[0] + 1;
    let ow = (wd + pad[1] + pad[3] - dil[1] * (kw - 1) - 1) / stride[1] + 1;
    let mg = m / group;
    let mut out = vec![0f32; n * m * oh * ow];
    for ni in 0..n {
        for mi in 0..m {
            let g = mi / mg;
            for y in 0..oh {
                for xx in 0..ow {
                    let mut s = b.map_or(0.0, |b| b.data[mi] as f64);
                    for ci in 0..cg {
                        let cin = g * cg + ci;
                        for ky in 0..kh {
                            let iy = (y * stride[0] + ky * dil[0]) as isize - pad[0] as isize;
                            if iy < 0 || iy >= h as isize {
                                continue;
                            }
                            for kx in 0..kw {
                                let ix = (xx * stride[1] + kx * dil[1]) as isize - pad[1] as isize;
                                if ix < 0 || ix >= wd as isize {
                                    continue;
                                }
                                let xv =
                                    x.data[((ni * c + cin) * h + iy as usize) * wd + ix as usize];
                                let wv = w.data[((mi * cg + ci) * kh + ky) * kw + kx];
                                s += xv as f64 * wv as f64;
                            }
                        }
                    }
                    out[((ni * m + mi) * oh + y) * ow + xx] = s as f32;
                }
            }
        }
    }
    Tensor::new(&[n, m, oh, ow], out)
}

/// 2-D transposed convolution, `x [N, C, H, W]`, `w [C, M/g, kh, kw]`.
pub fn conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: [usize; 2],
    pad: [usize; 4],
    dil: [usize; 2],
    group: usize,
) -> Tensor {
    let [n, c, h, wd] = x.dims[..] else { panic!() };
    let [c2, mg, kh, kw] = w.dims[..] else {
        panic!()
    };
    assert_eq!(c, c2);
    let m = mg * group;
    let cg = c / group;
    let oh = stride[0] * (h - 1) + dil[0] * (kh - 1) + 1 - pad[0] - pad[2];
    let ow = stride[1] * (wd - 1) + dil[1] * (kw - 1) + 1 - pad[1] - pad[3];
    let mut acc = vec![0f64; n * m * oh * ow];
    for ni in 0..n {
        for ci in 0..c {
            let g = ci / cg;
            for y in 0..h {
                for xx in 0..wd {
                    let xv = x.data[((ni * c + ci) * h + y) * wd + xx] as f64;
                    for mj in 0..mg {
                        let mo = g * mg + mj;
                        for ky in 0..kh {
                            let oy = (y * stride[0] + ky * dil[0]) as isize - pad[0] as isize;
                            if oy < 0 || oy >= oh as isize {
                                continue;
                            }
                            for kx in 0..kw {
                                let ox = (xx * stride[1] + kx * dil[1]) as isize - pad[1] as isize;
                                if ox < 0 || ox >= ow as isize {
                                    continue;
                                }
                                let wv = w.data[((ci * mg + mj) * kh + ky) * kw + kx] as f64;
                                acc[((ni * m + mo) * oh + oy as usize) * ow + ox as usize] +=
                                    xv * wv;
                            }
                        }
                    }
                }
            }
        }
    }
    let mut out: Vec<f32> = Vec::with_capacity(acc.len());
    for (i, v) in acc.iter().enumerate() {
        let mo = (i / (oh * ow)) % m;
        out.push((v + b.map_or(0.0, |b| b.data[mo] as f64)) as f32);
    }
    Tensor::new(&[n, m, oh, ow], out)
}

pub fn transpose(x: &Tensor, perm: &[usize]) -> Tensor {
    let od: Vec<usize> = perm.iter().map(|&p| x.dims[p]).collect();
    let s = strides(&x.dims);
    let n = x.data.len();
    let data = (0..n)
        .map(|flat| {
            let idx = unravel(flat, &od);
            let src: usize = perm.iter().enumerate().map(|(k, &p)| idx[k] * s[p]).sum();
            x.data[src]
        })
        .collect();
    Tensor::new(&od, data)
}

pub fn concat(xs: &[&Tensor], axis: usize) -> Tensor {
    let outer: usize = xs[0].dims[..axis].iter().product();
    let mut dims = xs[0].dims.clone();
    dims[axis] = xs.iter().map(|x| x.dims[axis]).sum();
    let mut data = Vec::new();
    for o in 0..outer {
        for x in xs {
            let inner: usize = x.dims[axis..].iter().product();
            data.extend_from_slice(&x.data[o * inner..(o + 1) * inner]);
        }
    }
    Tensor::new(&dims, data)
}

/// ONNX Slice semantics (clamping, negative indices and steps).
pub fn slice(x: &Tensor, starts: &[i64], ends: &[i64], axes: &[i64], steps: &[i64]) -> Tensor {
    let r = x.dims.len();
    let mut ranges: Vec<Vec<usize>> = x.dims.iter().map(|&d| (0..d).collect()).collect();
    for i in 0..starts.len() {
        let ax = if axes.is_empty() { i as i64 } else { axes[i] };
        let ax = if ax < 0 { ax + r as i64 } else { ax } as usize;
        let d = x.dims[ax] as i64;
        let step = if steps.is_empty() { 1 } else { steps[i] };
        let fix = |v: i64| if v < 0 { v.saturating_add(d) } else { v };
        let (mut s, mut e) = (fix(starts[i]), fix(ends[i]));
        if step > 0 {
            s = s.clamp(0, d);
            e = e.clamp(0, d);
        } else {
            s = s.clamp(0, d - 1);
            e = e.clamp(-1, d - 1);
        }
        let mut v = Vec::new();
        let mut k = s;
        while (step > 0 && k < e) || (step < 0 && k > e) {
            v.push(k as usize);
            k += step;
        }
        ranges[ax] = v;
    }
    let od: Vec<usize> = ranges.iter().map(Vec::len).collect();
    let st = strides(&x.dims);
    let n = od.iter().product();
    let data = (0..n)
        .map(|flat| {
            let idx = unravel(flat, &od);
            let src: usize = (0..r).map(|k| ranges[k][idx[k]] * st[k]).sum();
            x.data[src]
        })
        .collect();
    Tensor::new(&od, data)
}

pub fn leaky_relu(x: &Tensor, alpha: f64) -> Tensor {
    x.map(|v| if v >= 0.0 { v } else { alpha * v })
}

pub fn sigmoid(x: &Tensor) -> Tensor {
    x.map(|v| 1.0 / (1.0 + (-v).exp()))
}

pub fn softplus(x: &Tensor) -> Tensor {
    x.map(|v| v.exp().ln_1p())
}

/// How outputs are compared with the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tol {
    /// `|a - r| <= 1e-5 |r|` per element (element-wise ops).
    Elementwise,
    /// `|a - r| <= 1e-5 max|r|` (sums of products: Gemm, MatMul, Conv).
    Scaled,
}

pub const REL: f64 = 1e-5;

/// `Err` describing the worst element when `a` does not match `r`.
pub fn compare(a: &Tensor, r: &Tensor, tol: Tol) -> Result<f64, String> {
    if a.dims != r.dims {
        return Err(format!("shape {:?}, expected {:?}", a.dims, r.dims));
    }
    let scale = r.data.iter().fold(0f64, |m, &v| m.max((v as f64).abs()));
    let mut worst = (0f64, 0usize);
    for (i, (&x, &y)) in a.data.iter().zip(&r.data).enumerate() {
        let base = match tol {
            Tol::Elementwise => (y as f64).abs(),
            Tol::Scaled => scale,
        };
        let err = (x as f64 - y as f64).abs() / base.max(f64::MIN_POSITIVE);
        let err = if x == y { 0.0 } else { err };
        if err.is_nan() || err > worst.0 {
            worst = (err, i);
        }
    }
    if worst.0 <= REL {
        Ok(worst.0)
    } else {
        let i = worst.1;
        Err(format!(
            "relative error {:.3e} at flat index {i}: got {}, expected {}",
            worst.0, a.data[i], r.data[i]
        ))
    }
}

/// One model with inputs and reference outputs.
pub struct Case {
    pub name: String,
    pub model: Model,
    pub inputs: Vec<(String, Tensor)>,
    pub expected: Vec<(String, Tensor)>,
    pub tol: Tol,
}

fn b() -> Dim {
    Dim::sym("B")
}

fn dims_b(rest: &[usize]) -> Vec<Dim> {
    let mut v = vec![b()];
    v.extend(rest.iter().map(|&d| Dim::Fixed(d)));
    v
}

fn fixed(d: &[usize]) -> Vec<Dim> {
    d.iter().map(|&d| Dim::Fixed(d)).collect()
}

fn model(g: GraphBuilder) -> Model {
    Model::new(g)
        .producer("travatar-onnx tests", env!("CARGO_PKG_VERSION"))
        .metadata("case", "test")
}

fn init(g: &mut GraphBuilder, name: &str, t: &Tensor) -> Value {
    g.initializer(name, &t.dims, &t.data)
}

fn out(g: &mut GraphBuilder, v: Value, name: &str, t: &Tensor) {
    g.output(v, name, &dims_b(&t.dims[1..]));
}

/// A case with one batched input `x` and one output `y`.
fn unary(
    name: &str,
    seed: u64,
    dims: &[usize],
    (lo, hi): (f32, f32),
    tol: Tol,
    build: impl Fn(&mut GraphBuilder, Value) -> Value,
    reference: impl Fn(&Tensor) -> Tensor,
) -> Case {
    let mut r = rng(seed);
    let x = Tensor::random(&mut r, dims, lo, hi);
    let y = reference(&x);
    let mut g = GraphBuilder::new(name);
    let xv = g.input("x", &dims_b(&dims[1..]));
    let yv = build(&mut g, xv);
    out(&mut g, yv, "y", &y);
    Case {
        name: name.into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("y".into(), y)],
        tol,
    }
}

pub fn gemm_trans_b() -> Case {
    let mut r = rng(1);
    let z = Tensor::random(&mut r, &[3, 16], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[8, 16], -1.0, 1.0);
    let bias = Tensor::random(&mut r, &[8], -1.0, 1.0);
    let y = gemm(&z, &w, Some(&bias), 1.0, 1.0, true);
    let mut g = GraphBuilder::new("gemm_trans_b");
    let zv = g.input("z", &dims_b(&[16]));
    let wv = init(&mut g, "fc.w", &w);
    let bv = init(&mut g, "fc.b", &bias);
    let h = g.gemm(
        zv,
        wv,
        Some(bv),
        GemmAttrs {
            trans_b: true,
            ..Default::default()
        },
    );
    out(&mut g, h, "y", &y);
    Case {
        name: "gemm_trans_b".into(),
        model: model(g),
        inputs: vec![("z".into(), z)],
        expected: vec![("y".into(), y)],
        tol: Tol::Scaled,
    }
}

pub fn gemm_alpha_beta() -> Case {
    let mut r = rng(2);
    let z = Tensor::random(&mut r, &[2, 5], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[5, 7], -1.0, 1.0);
    let c = Tensor::random(&mut r, &[1, 7], -1.0, 1.0);
    let y = gemm(&z, &w, Some(&c), 0.5, 2.0, false);
    let mut g = GraphBuilder::new("gemm_alpha_beta");
    let zv = g.input("z", &dims_b(&[5]));
    let wv = init(&mut g, "w", &w);
    let cv = init(&mut g, "c", &c);
    let h = g.gemm(
        zv,
        wv,
        Some(cv),
        GemmAttrs {
            alpha: 0.5,
            beta: 2.0,
            ..Default::default()
        },
    );
    out(&mut g, h, "y", &y);
    Case {
        name: "gemm_alpha_beta".into(),
        model: model(g),
        inputs: vec![("z".into(), z)],
        expected: vec![("y".into(), y)],
        tol: Tol::Scaled,
    }
}

pub fn matmul_cases() -> Case {
    let mut r = rng(3);
    let x = Tensor::random(&mut r, &[2, 5, 6], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[6, 4], -1.0, 1.0);
    let yb = Tensor::random(&mut r, &[2, 4, 3], -1.0, 1.0);
    let h = matmul(&x, &w);
    let y = matmul(&h, &yb);
    let mut g = GraphBuilder::new("matmul");
    let xv = g.input("x", &dims_b(&[5, 6]));
    let ybv = g.input("yb", &dims_b(&[4, 3]));
    let wv = init(&mut g, "w", &w);
    let hv = g.matmul(xv, wv);
    let yv = g.matmul(hv, ybv);
    out(&mut g, hv, "h", &h);
    out(&mut g, yv, "y", &y);
    Case {
        name: "matmul".into(),
        model: model(g),
        inputs: vec![("x".into(), x), ("yb".into(), yb)],
        expected: vec![("h".into(), h), ("y".into(), y)],
        tol: Tol::Scaled,
    }
}

pub fn leaky_relu_case() -> Case {
    unary(
        "leaky_relu",
        4,
        &[3, 10],
        (-2.0, 2.0),
        Tol::Elementwise,
        |g, x| g.leaky_relu(x, 0.2),
        |x| leaky_relu(x, 0.2f32 as f64),
    )
}

pub fn relu_case() -> Case {
    unary(
        "relu",
        5,
        &[2, 9],
        (-2.0, 2.0),
        Tol::Elementwise,
        |g, x| g.relu(x),
        |x| x.map(|v| v.max(0.0)),
    )
}

pub fn exp_case() -> Case {
    unary(
        "exp",
        6,
        &[3, 7],
        (-4.0, 4.0),
        Tol::Elementwise,
        |g, x| g.exp(x),
        |x| x.map(f64::exp),
    )
}

pub fn softplus_case() -> Case {
    unary(
        "softplus",
        7,
        &[3, 7],
        (-6.0, 6.0),
        Tol::Elementwise,
        |g, x| g.softplus(x),
        softplus,
    )
}

/// Compared relative to the largest output (~1), not per element: ONNX
/// Runtime's CPU Sigmoid (MLAS) is a rational approximation with an absolute
/// error up to ~1.2e-7, so its per-element relative error grows where the
/// output is small (measured with Python's onnxruntime 1.31.1: 2.8e-5 at
/// x = -6, 2.4e-4 at x = -8; below 1e-5 for x > -4).
pub fn sigmoid_case() -> Case {
    unary(
        "sigmoid",
        8,
        &[3, 7],
        (-6.0, 6.0),
        Tol::Scaled,
        |g, x| g.sigmoid(x),
        sigmoid,
    )
}

/// The decoders' upsampling layer: kernel 4, stride 2, pad 1 doubles H, W.
pub fn conv_transpose_k4s2p1() -> Case {
    let mut r = rng(9);
    let x = Tensor::random(&mut r, &[2, 6, 4, 4], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[6, 3, 4, 4], -1.0, 1.0);
    let bias = Tensor::random(&mut r, &[3], -1.0, 1.0);
    let y = conv_transpose2d(&x, &w, Some(&bias), [2, 2], [1; 4], [1, 1], 1);
    assert_eq!(y.dims, [2, 3, 8, 8]);
    let mut g = GraphBuilder::new("conv_transpose_k4s2p1");
    let xv = g.input("x", &dims_b(&[6, 4, 4]));
    let wv = init(&mut g, "up.w", &w);
    let bv = init(&mut g, "up.b", &bias);
    let yv = g.conv_transpose(xv, wv, Some(bv), &ConvTransposeAttrs::square(2, 1));
    out(&mut g, yv, "y", &y);
    Case {
        name: "conv_transpose_k4s2p1".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("y".into(), y)],
        tol: Tol::Scaled,
    }
}

/// Grouped, dilated, asymmetric padding, no bias.
pub fn conv_transpose_grouped() -> Case {
    let mut r = rng(10);
    let x = Tensor::random(&mut r, &[2, 4, 3, 5], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[4, 3, 3, 2], -1.0, 1.0);
    let y = conv_transpose2d(&x, &w, None, [2, 1], [1, 0, 0, 1], [2, 1], 2);
    let mut g = GraphBuilder::new("conv_transpose_grouped");
    let xv = g.input("x", &dims_b(&[4, 3, 5]));
    let wv = init(&mut g, "w", &w);
    let attrs = ConvTransposeAttrs {
        strides: vec![2, 1],
        pads: vec![1, 0, 0, 1],
        dilations: vec![2, 1],
        group: 2,
        ..Default::default()
    };
    let yv = g.conv_transpose(xv, wv, None, &attrs);
    out(&mut g, yv, "y", &y);
    Case {
        name: "conv_transpose_grouped".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("y".into(), y)],
        tol: Tol::Scaled,
    }
}

pub fn conv_case() -> Case {
    let mut r = rng(11);
    let x = Tensor::random(&mut r, &[2, 4, 7, 6], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[5, 4, 3, 3], -1.0, 1.0);
    let bias = Tensor::random(&mut r, &[5], -1.0, 1.0);
    let y = conv2d(&x, &w, Some(&bias), [2, 2], [1; 4], [1, 1], 1);
    let mut g = GraphBuilder::new("conv");
    let xv = g.input("x", &dims_b(&[4, 7, 6]));
    let wv = init(&mut g, "w", &w);
    let bv = init(&mut g, "b", &bias);
    let yv = g.conv(xv, wv, Some(bv), &ConvAttrs::square(2, 1));
    out(&mut g, yv, "y", &y);
    Case {
        name: "conv".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("y".into(), y)],
        tol: Tol::Scaled,
    }
}

pub fn conv_grouped() -> Case {
    let mut r = rng(12);
    let x = Tensor::random(&mut r, &[2, 4, 9, 8], -1.0, 1.0);
    let w = Tensor::random(&mut r, &[6, 2, 3, 3], -1.0, 1.0);
    let y = conv2d(&x, &w, None, [1, 2], [2, 1, 0, 1], [2, 1], 2);
    let mut g = GraphBuilder::new("conv_grouped");
    let xv = g.input("x", &dims_b(&[4, 9, 8]));
    let wv = init(&mut g, "w", &w);
    let attrs = ConvAttrs {
        strides: vec![1, 2],
        pads: vec![2, 1, 0, 1],
        dilations: vec![2, 1],
        group: 2,
    };
    let yv = g.conv(xv, wv, None, &attrs);
    out(&mut g, yv, "y", &y);
    Case {
        name: "conv_grouped".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("y".into(), y)],
        tol: Tol::Scaled,
    }
}

pub fn reshape_transpose() -> Case {
    let mut r = rng(13);
    let x = Tensor::random(&mut r, &[2, 3, 4, 5], -1.0, 1.0);
    let h = x.reshape(&[2, 12, 5]);
    let t = transpose(&h, &[0, 2, 1]);
    let f = t.reshape(&[2, 60]);
    let mut g = GraphBuilder::new("reshape_transpose");
    let xv = g.input("x", &dims_b(&[3, 4, 5]));
    let hv = g.reshape(xv, &[0, 12, 5]);
    let tv = g.transpose(hv, &[0, 2, 1]);
    let fv = g.reshape(tv, &[0, -1]);
    out(&mut g, tv, "t", &t);
    out(&mut g, fv, "f", &f);
    Case {
        name: "reshape_transpose".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("t".into(), t), ("f".into(), f)],
        tol: Tol::Elementwise,
    }
}

pub fn concat_case() -> Case {
    let mut r = rng(14);
    let a = Tensor::random(&mut r, &[2, 3, 4], -1.0, 1.0);
    let bt = Tensor::random(&mut r, &[2, 2, 4], -1.0, 1.0);
    let c = Tensor::random(&mut r, &[2, 3, 1], -1.0, 1.0);
    let y1 = concat(&[&a, &bt], 1);
    let y2 = concat(&[&a, &c, &a], 2);
    let mut g = GraphBuilder::new("concat");
    let av = g.input("a", &dims_b(&[3, 4]));
    let bv = g.input("b", &dims_b(&[2, 4]));
    let cv = g.input("c", &dims_b(&[3, 1]));
    let y1v = g.concat(&[av, bv], 1);
    let y2v = g.concat(&[av, cv, av], -1);
    out(&mut g, y1v, "y1", &y1);
    out(&mut g, y2v, "y2", &y2);
    Case {
        name: "concat".into(),
        model: model(g),
        inputs: vec![("a".into(), a), ("b".into(), bt), ("c".into(), c)],
        expected: vec![("y1".into(), y1), ("y2".into(), y2)],
        tol: Tol::Elementwise,
    }
}

pub fn slice_case() -> Case {
    let mut r = rng(15);
    let x = Tensor::random(&mut r, &[2, 10, 6], -1.0, 1.0);
    let y1 = slice(&x, &[1, 0], &[8, i64::MAX], &[1, 2], &[2, 1]);
    let y2 = slice(&x, &[-1], &[-100], &[-1], &[-2]);
    let y3 = slice(&x, &[0, 2], &[1, 5], &[], &[]);
    let mut g = GraphBuilder::new("slice");
    let xv = g.input("x", &dims_b(&[10, 6]));
    let a = g.slice(xv, &[1, 0], &[8, i64::MAX], &[1, 2], &[2, 1]);
    let bv = g.slice(xv, &[-1], &[-100], &[-1], &[-2]);
    let cv = g.slice(xv, &[0, 2], &[1, 5], &[], &[]);
    out(&mut g, a, "y1", &y1);
    out(&mut g, bv, "y2", &y2);
    g.output(cv, "y3", &fixed(&y3.dims));
    Case {
        name: "slice".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("y1".into(), y1), ("y2".into(), y2), ("y3".into(), y3)],
        tol: Tol::Elementwise,
    }
}

pub fn split_squeeze() -> Case {
    let mut r = rng(16);
    let x = Tensor::random(&mut r, &[2, 6, 4], -1.0, 1.0);
    let p0 = slice(&x, &[0], &[1], &[1], &[]);
    let p1 = slice(&x, &[1], &[3], &[1], &[]);
    let p2 = slice(&x, &[3], &[6], &[1], &[]);
    let s0 = p0.reshape(&[2, 4]);
    let u = p1.reshape(&[2, 2, 1, 4]);
    let mut g = GraphBuilder::new("split_squeeze");
    let xv = g.input("x", &dims_b(&[6, 4]));
    let parts = g.split(xv, 1, &[1, 2, 3]);
    let s0v = g.squeeze(parts[0], &[1]);
    let uv = g.unsqueeze(parts[1], &[2]);
    let idv = g.identity(parts[2]);
    out(&mut g, s0v, "s0", &s0);
    out(&mut g, uv, "u", &u);
    out(&mut g, idv, "p2", &p2);
    Case {
        name: "split_squeeze".into(),
        model: model(g),
        inputs: vec![("x".into(), x)],
        expected: vec![("s0".into(), s0), ("u".into(), u), ("p2".into(), p2)],
        tol: Tol::Elementwise,
    }
}

pub fn broadcast_arith() -> Case {
    let mut r = rng(17);
    let a = Tensor::random(&mut r, &[2, 3, 4, 5], -1.0, 1.0);
    let m = Tensor::random(&mut r, &[3, 1, 5], -1.0, 1.0);
    let c = Tensor::random(&mut r, &[5], -1.0, 1.0);
    let p = Tensor::random(&mut r, &[2, 1, 4, 1], -1.0, 1.0);
    let q = Tensor::random(&mut r, &[1, 3, 1, 5], 0.5, 2.0);
    let y1 = broadcast(&broadcast(&a, &m, |x, y| x * y), &c, |x, y| x + y);
    let y1 = y1.map(|v| v + 1.0);
    let y2 = broadcast(&p, &q, |x, y| x + y);
    let y3 = broadcast(&broadcast(&p, &q, |x, y| x - y), &q, |x, y| x / y);
    let mut g = GraphBuilder::new("broadcast_arith");
    let av = g.input("a", &dims_b(&[3, 4, 5]));
    let pv = g.input("p", &dims_b(&[1, 4, 1]));
    let mv = init(&mut g, "m", &m);
    let cv = init(&mut g, "c", &c);
    let qv = g.constant(&q.dims, &q.data);
    let one = g.scalar(1.0);
    let t = g.mul(av, mv);
    let t = g.add(t, cv);
    let y1v = g.add(t, one);
    let y2v = g.add(pv, qv);
    let d = g.sub(pv, qv);
    let y3v = g.div(d, qv);
    out(&mut g, y1v, "y1", &y1);
    out(&mut g, y2v, "y2", &y2);
    out(&mut g, y3v, "y3", &y3);
    Case {
        name: "broadcast_arith".into(),
        model: model(g),
        inputs: vec![("a".into(), a), ("p".into(), p)],
        expected: vec![("y1".into(), y1), ("y2".into(), y2), ("y3".into(), y3)],
        tol: Tol::Elementwise,
    }
}

/// A miniature of the decoders end to end: an MLP from `z` to a 2x2 feature
/// map, then two k4 s2 p1 ConvTranspose upsamplings to 8x8, with the
/// appearance decoder's light branch `F_lin' = ConvT(F_lin * (F_nlin + 1))`
/// (no bias, no activation: linear in `light`), and a sigmoid opacity head.
pub fn decoder_stack() -> Case {
    let mut r = rng(18);
    let bsz = 3;
    let z = Tensor::random(&mut r, &[bsz, 16], -1.0, 1.0);
    let l = Tensor::random(&mut r, &[bsz, 12], 0.0, 1.0);
    let w1 = Tensor::random(&mut r, &[32, 16], -0.3, 0.3);
    let b1 = Tensor::random(&mut r, &[32], -0.1, 0.1);
    let w2 = Tensor::random(&mut r, &[32, 32], -0.3, 0.3);
    let b2 = Tensor::random(&mut r, &[32], -0.1, 0.1);
    let wl = Tensor::random(&mut r, &[32, 12], -0.3, 0.3);
    let up1 = Tensor::random(&mut r, &[8, 6, 4, 4], -0.2, 0.2);
    let up1b = Tensor::random(&mut r, &[6], -0.1, 0.1);
    let upl1 = Tensor::random(&mut r, &[8, 6, 4, 4], -0.2, 0.2);
    let up2 = Tensor::random(&mut r, &[6, 3, 4, 4], -0.2, 0.2);
    let upl2 = Tensor::random(&mut r, &[6, 3, 4, 4], -0.2, 0.2);
    let alpha = 0.2f32 as f64;

    // Reference.
    let h = leaky_relu(&gemm(&z, &w1, Some(&b1), 1.0, 1.0, true), alpha);
    let h = leaky_relu(&gemm(&h, &w2, Some(&b2), 1.0, 1.0, true), alpha);
    let fn0 = h.reshape(&[bsz, 8, 2, 2]);
    let fl0 = gemm(&l, &wl, None, 1.0, 1.0, true).reshape(&[bsz, 8, 2, 2]);
    let ct = |x: &Tensor, w: &Tensor, b: Option<&Tensor>| {
        conv_transpose2d(x, w, b, [2, 2], [1; 4], [1, 1], 1)
    };
    let fn1 = leaky_relu(&ct(&fn0, &up1, Some(&up1b)), alpha);
    let fl1 = ct(&broadcast(&fl0, &fn0, |a, b| a * (b + 1.0)), &upl1, None);
    let rgb = ct(&broadcast(&fl1, &fn1, |a, b| a * (b + 1.0)), &upl2, None);
    let opacity = sigmoid(&ct(&fn1, &up2, None));

    let mut g = GraphBuilder::new("decoder_stack");
    g.doc("MLP + ConvTranspose stack with a light-linear branch");
    let zv = g.input("z", &dims_b(&[16]));
    let lv = g.input("light", &dims_b(&[12]));
    let tb = GemmAttrs {
        trans_b: true,
        ..Default::default()
    };
    let (w1v, b1v) = (init(&mut g, "fc1.w", &w1), init(&mut g, "fc1.b", &b1));
    let (w2v, b2v) = (init(&mut g, "fc2.w", &w2), init(&mut g, "fc2.b", &b2));
    let wlv = init(&mut g, "light.w", &wl);
    let up1v = init(&mut g, "up1.w", &up1);
    let up1bv = init(&mut g, "up1.b", &up1b);
    let upl1v = init(&mut g, "light_up1.w", &upl1);
    let up2v = init(&mut g, "up2.w", &up2);
    let upl2v = init(&mut g, "light_up2.w", &upl2);
    let up = ConvTransposeAttrs::square(2, 1);
    let one = g.scalar(1.0);

    let hv = g.gemm(zv, w1v, Some(b1v), tb);
    let hv = g.leaky_relu(hv, 0.2);
    let hv = g.gemm(hv, w2v, Some(b2v), tb);
    let hv = g.leaky_relu(hv, 0.2);
    let fn0v = g.reshape(hv, &[0, 8, 2, 2]);
    let fn0v = g.set_name(fn0v, "f_nlin0");
    let flv = g.gemm(lv, wlv, None, tb);
    let fl0v = g.reshape(flv, &[-1, 8, 2, 2]);
    let t = g.conv_transpose(fn0v, up1v, Some(up1bv), &up);
    let fn1v = g.leaky_relu(t, 0.2);
    let gate0 = g.add(fn0v, one);
    let t = g.mul(fl0v, gate0);
    let fl1v = g.conv_transpose(t, upl1v, None, &up);
    let gate1 = g.add(fn1v, one);
    let t = g.mul(fl1v, gate1);
    let rgbv = g.conv_transpose(t, upl2v, None, &up);
    let t = g.conv_transpose(fn1v, up2v, None, &up);
    let opv = g.sigmoid(t);
    out(&mut g, rgbv, "rgb", &rgb);
    out(&mut g, opv, "opacity", &opacity);
    Case {
        name: "decoder_stack".into(),
        model: model(g).doc("travatar-onnx end-to-end test model"),
        inputs: vec![("z".into(), z), ("light".into(), l)],
        expected: vec![("rgb".into(), rgb), ("opacity".into(), opacity)],
        tol: Tol::Scaled,
    }
}

/// Every case, in a fixed order.
pub fn all_cases() -> Vec<Case> {
    vec![
        gemm_trans_b(),
        gemm_alpha_beta(),
        matmul_cases(),
        leaky_relu_case(),
        relu_case(),
        exp_case(),
        softplus_case(),
        sigmoid_case(),
        conv_transpose_k4s2p1(),
        conv_transpose_grouped(),
        conv_case(),
        conv_grouped(),
        reshape_transpose(),
        concat_case(),
        slice_case(),
        split_squeeze(),
        broadcast_arith(),
        decoder_stack(),
    ]
}
