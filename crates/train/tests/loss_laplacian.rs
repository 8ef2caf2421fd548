//! The expression-aware Laplacian loss against core: the gather product
//! against `CsrMatrix::mul_vec3`, the tensor projection against
//! `BlendshapeProjector::project` (both to 1e-5), the loss against a naive
//! sum over core's results, zero for in-span shapes, gradients, `unpose`.

use burn::prelude::*;
use burn::tensor::Distribution;
use glam::Vec3;
use travatar_core::mesh::{
    BlendshapeProjector, Mesh, cotangent_laplacian, procedural, uniform_laplacian,
};
use travatar_core::primitives::{DEFAULT_VOLRADIUS_MM, to_model_units};
use travatar_train::loss::*;
use travatar_train::model::apply_pose;
use travatar_train::model::encoder::rotation_from_6d;

fn device() -> Device {
    Device::flex().autodiff()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn to_tensor(v: &[Vec3], d: &Device) -> Tensor<3> {
    let flat: Vec<f32> = v.iter().flat_map(|p| p.to_array()).collect();
    Tensor::from_data(TensorData::new(flat, [1, v.len(), 3]), d)
}

fn to_vec3(t: Tensor<3>) -> Vec<Vec3> {
    values(t)
        .chunks_exact(3)
        .map(|c| Vec3::new(c[0], c[1], c[2]))
        .collect()
}

fn max_diff(a: &[Vec3], b: &[Vec3]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).abs().max_element())
        .fold(0.0, f32::max)
}

/// A head in model units (mm / 256) with three blendshapes and a face weight.
fn template() -> Mesh {
    let mut m = procedural::head(10, 14);
    m.positions = to_model_units(&m.positions, DEFAULT_VOLRADIUS_MM);
    let jaw: Vec<Vec3> = m
        .positions
        .iter()
        .map(|p| Vec3::new(0.0, -0.2 * (-p.y).max(0.0), 0.05 * p.z))
        .collect();
    let smile: Vec<Vec3> = m
        .positions
        .iter()
        .map(|p| Vec3::new(0.1 * p.x, 0.3 * p.x * p.x, 0.0))
        .collect();
    let blink: Vec<Vec3> = m
        .positions
        .iter()
        .map(|p| Vec3::new(0.0, (p.y * 12.0).sin() * 0.01, (p.x * 18.0).cos() * 0.004))
        .collect();
    m.add_morph_target("jawOpen", jaw).unwrap();
    m.add_morph_target("mouthSmile", smile).unwrap();
    m.add_morph_target("eyeBlink", blink).unwrap();
    m
}

/// A shape off the blendshape span: the neutral with a wobble.
fn off_span(m: &Mesh) -> Vec<Vec3> {
    m.positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            *p + 0.01
                * Vec3::new(
                    (i as f32 * 0.7).sin(),
                    (i as f32 * 1.3).cos(),
                    (i as f32).sin(),
                )
        })
        .collect()
}

#[test]
fn gather_laplacian_matches_core_csr() {
    let d = device();
    let m = template();
    let v = off_span(&m);
    for l in [
        uniform_laplacian(m.n_vertices(), &m.triangles).unwrap(),
        cotangent_laplacian(&m.positions, &m.triangles).unwrap(),
    ] {
        let rows = SparseRows::from_csr(&l, &d);
        let got = to_vec3(rows.apply(to_tensor(&v, &d)));
        let want = l.mul_vec3(&v);
        let e = max_diff(&got, &want);
        assert!(e < 1e-5, "max difference {e}");
    }
    // Batched: item 1 is item 0 doubled.
    let l = uniform_laplacian(m.n_vertices(), &m.triangles).unwrap();
    let rows = SparseRows::from_csr(&l, &d);
    let x = to_tensor(&v, &d);
    let two = rows.apply(Tensor::cat(vec![x.clone(), x.mul_scalar(2.0)], 0));
    let vals = values(two);
    let half = vals.len() / 2;
    for i in 0..half {
        assert!((vals[half + i] - 2.0 * vals[i]).abs() < 1e-5);
    }
}

#[test]
fn tensor_projection_matches_core_projector() {
    let d = device();
    let m = template();
    let core = BlendshapeProjector::new(&m).unwrap();
    let basis = ProjectionBasis::from_mesh(&m, &d).unwrap();
    assert_eq!(basis.rank(), core.rank());
    for v in [off_span(&m), m.blend(&[0.5, -0.2, 0.8]).unwrap()] {
        let got = to_vec3(basis.project(to_tensor(&v, &d)));
        let want = core.project(&v).unwrap();
        let e = max_diff(&got, &want);
        assert!(e < 1e-5, "max difference {e}");
    }
    // Dependent blendshapes are dropped as core drops them.
    let mut m2 = m.clone();
    let comb: Vec<Vec3> = m.morph_targets[0]
        .deltas
        .iter()
        .zip(&m.morph_targets[1].deltas)
        .map(|(a, b)| 2.0 * *a - *b)
        .collect();
    m2.add_morph_target("combo", comb).unwrap();
    let core2 = BlendshapeProjector::new(&m2).unwrap();
    let basis2 = ProjectionBasis::from_mesh(&m2, &d).unwrap();
    assert_eq!(basis2.rank(), core2.rank());
    assert_eq!(basis2.dropped, [core2.dropped()[0].index]);
}

#[test]
fn loss_matches_naive_sum_over_core_results() {
    let d = device();
    let mut m = template();
    let n = m.n_vertices();
    // A graded mask so the weights matter.
    let mask: Vec<f32> = (0..n).map(|i| (i % 5) as f32 / 4.0).collect();
    m.set_face_weight(mask.clone()).unwrap();
    let cfg = LaplacianConfig::new();
    let loss = LaplacianLoss::from_mesh(&m, &cfg, &d).unwrap();
    let l = uniform_laplacian(n, &m.triangles).unwrap();
    let core = BlendshapeProjector::new(&m).unwrap();
    let s = cfg.vertex_scale as f32;
    let items = [off_span(&m), m.blend(&[0.1, 0.7, -0.4]).unwrap()];
    let mut naive = 0.0f64;
    for v in &items {
        let sv: Vec<Vec3> = v.iter().map(|p| s * *p).collect();
        let base = core.project(&sv).unwrap();
        let diff: Vec<Vec3> = sv.iter().zip(&base).map(|(a, b)| *a - *b).collect();
        let r = l.mul_vec3(&diff);
        for (i, ri) in r.iter().enumerate() {
            let w = 0.1 + 0.9 * mask[i];
            naive += (w * ri.length_squared()) as f64;
        }
    }
    naive /= items.len() as f64;
    let batch = Tensor::cat(items.iter().map(|v| to_tensor(v, &d)).collect(), 0);
    let got = scalar(loss.forward(batch)) as f64;
    assert!(
        naive > 1e-3,
        "fixture: the loss should not vanish ({naive})"
    );
    assert!(((got - naive) / naive).abs() < 1e-4, "{got} vs {naive}");

    // A shape in the blendshape span has (nearly) no loss.
    let in_span = m.blend(&[0.3, -0.6, 1.0]).unwrap();
    let z = scalar(loss.forward(to_tensor(&in_span, &d))) as f64;
    assert!(z < 1e-6 * naive, "{z}");
}

#[test]
fn gradients_flow_through_the_head_pose() {
    let d = device();
    let m = template();
    let loss = LaplacianLoss::from_mesh(&m, &LaplacianConfig::new(), &d).unwrap();
    let n = m.n_vertices();
    let dv = Tensor::<3>::random([2, n, 3], Distribution::Normal(0.0, 0.01), &d).require_grad();
    let tmpl = to_tensor(&m.positions, &d).reshape([n, 3]);
    let six = Tensor::<2>::random([2, 6], Distribution::Normal(0.0, 0.3), &d);
    let rot = rotation_from_6d(six);
    let t = Tensor::<2>::random([2, 3], Distribution::Normal(0.0, 0.1), &d);
    let posed = apply_pose(tmpl.clone(), dv.clone(), rot.clone(), t.clone());
    let local = unpose(posed, rot, t);
    // unpose inverts apply_pose.
    let want = values(dv.clone() + tmpl.unsqueeze_dim::<3>(0));
    let got = values(local.clone());
    let e = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(e < 1e-5, "{e}");
    let g = loss.forward(local).backward();
    let gv = values(dv.grad(&g).expect("gradient to dv"));
    assert!(gv.iter().all(|x| x.is_finite()) && gv.iter().any(|x| *x != 0.0));
}

#[test]
fn bad_sizes_are_refused() {
    let d = device();
    let m = template();
    let basis = ProjectionBasis::from_mesh(&m, &d).unwrap();
    let l = uniform_laplacian(4, &[[0, 1, 2], [0, 2, 3]]).unwrap();
    let e = LaplacianLoss::new(&l, basis, &[1.0; 4], &LaplacianConfig::new(), &d).unwrap_err();
    assert!(e.to_string().contains("4x4"), "{e}");
    let zero = vec![Vec3::ZERO; 3];
    assert!(ProjectionBasis::from_shapes(&zero, &[], 1e-6, &d).is_err());
}
