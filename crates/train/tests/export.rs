//! Export of the model to a package, checked by running the ONNX files in
//! ONNX Runtime (ort, loading the library from `ORT_DYLIB_PATH`) against the
//! burn model: tiny, randomly initialised models (untied biases made
//! non-zero), batch 2, random `z`, `light` and `view_dir`.
//!
//! Without the library the ONNX Runtime tests print a note and pass, unless
//! `TRAVATAR_REQUIRE_ORT=1` (set by `cargo xtask test`), where they fail
//! saying what is missing.

use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Distribution, TensorData};
use ort::session::Session;
use ort::value::Tensor as OrtTensor;
use std::collections::HashMap;
use travatar_core::config::{AppearanceVariant, AvatarConfig};
use travatar_core::mesh::{Mesh, procedural};
use travatar_core::package::interface::{
    INPUT_BLENDSHAPES, INPUT_LIGHT, INPUT_VIEW_DIR, INPUT_Z, OUTPUT_OPACITY, OUTPUT_RGB,
    OUTPUT_TRANSFORMS, OUTPUT_VERTICES, OUTPUT_Z,
};
use travatar_core::package::*;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::rig::stage::fibonacci_sphere;
use travatar_ort_testing::{runtime, session};
use travatar_train::export::*;
use travatar_train::model::*;

/// A dense row-major tensor.
#[derive(Clone, Debug, PartialEq)]
struct Dense {
    dims: Vec<usize>,
    data: Vec<f32>,
}

fn run(session: &mut Session, inputs: &[(&str, &Dense)]) -> HashMap<String, Dense> {
    let feed: Vec<(
        std::borrow::Cow<'_, str>,
        ort::session::SessionInputValue<'_>,
    )> = inputs
        .iter()
        .map(|(n, t)| {
            let shape: Vec<i64> = t.dims.iter().map(|&d| d as i64).collect();
            let v = OrtTensor::from_array((shape, t.data.clone())).expect("input tensor");
            (n.to_string().into(), v.into())
        })
        .collect();
    let outputs = session.run(feed).expect("ONNX Runtime runs the model");
    outputs
        .iter()
        .map(|(name, v)| {
            let a = v
                .try_extract_array::<f32>()
                .unwrap_or_else(|e| panic!("output {name}: {e}"));
            (
                name.to_string(),
                Dense {
                    dims: a.shape().to_vec(),
                    data: a.iter().copied().collect(),
                },
            )
        })
        .collect()
}

// ---- models ----

fn device() -> Device {
    Device::flex()
}

fn dense<const D: usize>(t: Tensor<D>) -> Dense {
    Dense {
        dims: t.dims().to_vec(),
        data: t.into_data().try_into_vec_as::<f32>().unwrap(),
    }
}

fn tensor<const D: usize>(d: &Dense, device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(d.data.clone(), d.dims.clone()), device)
}

fn random(dims: &[usize], dist: Distribution, device: &Device) -> Dense {
    let n: usize = dims.iter().product();
    dense(Tensor::<1>::random([n], dist, device)).reshape(dims)
}

impl Dense {
    fn reshape(mut self, dims: &[usize]) -> Dense {
        assert_eq!(dims.iter().product::<usize>(), self.data.len());
        self.dims = dims.to_vec();
        self
    }
    fn combine(&self, a: f32, other: &Dense, b: f32) -> Dense {
        Dense {
            dims: self.dims.clone(),
            data: self
                .data
                .iter()
                .zip(&other.data)
                .map(|(x, y)| a * x + b * y)
                .collect(),
        }
    }
}

/// max |got - want| / max |want|, after checking the shapes.
fn rel_err(what: &str, got: &Dense, want: &Dense) -> f64 {
    assert_eq!(got.dims, want.dims, "{what}: shapes");
    let num = got
        .data
        .iter()
        .zip(&want.data)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max);
    let den = want
        .data
        .iter()
        .map(|y| (*y as f64).abs())
        .fold(0.0, f64::max);
    assert!(den > 0.0, "{what}: reference is all zeros");
    num / den
}

struct Fixture {
    config: AvatarConfig,
    model: AvatarModel,
    mesh: Mesh,
    layout: PrimitiveLayout,
}

/// A tiny model of `variant`, untied biases random (they start at zero),
/// on a procedural head template.
fn fixture(variant: AppearanceVariant, untied: bool, seed: u64) -> Fixture {
    let device = device();
    device.seed(seed);
    let mesh = procedural::head(6, 8);
    let mut config = AvatarConfig::tiny();
    config.n_mesh = mesh.n_vertices();
    config.appearance = variant;
    config.untied_bias = untied;
    let mut model = AvatarModelConfig::from_avatar(&config, 1)
        .unwrap()
        .init(&device);
    let randomise = |ups: &mut Vec<travatar_train::model::layers::UpConv>| {
        for up in ups.iter_mut() {
            if let Some(b) = &up.untied_bias {
                let t = Tensor::random(b.val().dims(), Distribution::Normal(0.0, 0.3), &device);
                up.untied_bias = Some(Param::from_tensor(t));
            }
        }
    };
    randomise(&mut model.transform.net.ups);
    randomise(&mut model.opacity.net.ups);
    randomise(&mut model.appearance.ups);
    let t: Vec<f32> = mesh
        .positions
        .iter()
        .flat_map(|p| (*p / config.volradius_mm).to_array())
        .collect();
    let model = model.with_template(tensor(
        &Dense {
            dims: vec![mesh.n_vertices(), 3],
            data: t,
        },
        &device,
    ));
    let layout = PrimitiveLayout::new(&mesh, config.prim_grid()).unwrap();
    Fixture {
        config,
        model,
        mesh,
        layout,
    }
}

struct Inputs {
    z: Dense,
    light: Dense,
    view: Dense,
}

fn inputs(config: &AvatarConfig, b: usize) -> Inputs {
    let device = device();
    let d = Tensor::<2>::random([b, 3], Distribution::Normal(0.0, 1.0), &device);
    let norm = d.clone().powf_scalar(2.0).sum_dim(1).sqrt();
    let view = dense(d / norm);
    Inputs {
        z: random(&[b, config.z_dim], Distribution::Normal(0.0, 1.0), &device),
        light: random(
            &[b, config.n_lights],
            Distribution::Uniform(0.0, 1.0),
            &device,
        ),
        view,
    }
}

/// The burn model's decoder outputs in the package's layouts.
fn burn_outputs(f: &Fixture, x: &Inputs) -> HashMap<String, Dense> {
    let device = device();
    let (z, light, view) = (
        tensor::<2>(&x.z, &device),
        tensor::<2>(&x.light, &device),
        tensor::<2>(&x.view, &device),
    );
    let dv = f.model.mesh.forward(z.clone());
    let vertices = dv + f.model.template.clone().unsqueeze_dim::<3>(0);
    let (t, o, rgb) = f.model.decode(z, LightInput::Grey(light), view);
    let [b, v3, n] = rgb.dims();
    let v = v3 / 3;
    let opacity = o.swap_dims(1, 2); // [B, n_prim, m^3]
    let rgb = rgb.reshape([b, 3, v, n]).permute([0, 3, 2, 1]); // [B, n_prim, m^3, 3]
    [
        (OUTPUT_VERTICES, dense(vertices)),
        (OUTPUT_TRANSFORMS, dense(t)),
        (OUTPUT_OPACITY, dense(opacity)),
        (OUTPUT_RGB, dense(rgb)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

fn onnx_outputs(s: &mut Session, x: &Inputs) -> HashMap<String, Dense> {
    run(
        s,
        &[
            (INPUT_Z, &x.z),
            (INPUT_LIGHT, &x.light),
            (INPUT_VIEW_DIR, &x.view),
        ],
    )
}

fn spec<'a>(f: &'a Fixture, expression: Option<ExpressionExport<'a>>) -> ExportSpec<'a> {
    let dirs: Vec<_> = fibonacci_sphere(f.config.n_lights)
        .iter()
        .map(|d| d.as_vec3())
        .collect();
    let frames = [
        vec![0.1f32; f.config.n_lights],
        vec![1.0; f.config.n_lights],
    ];
    ExportSpec {
        config: &f.config,
        layout: &f.layout,
        template: &f.mesh,
        lights: Lights::from_directions(&dirs),
        light_scale: LightScale::from_light_vectors(frames.iter().map(|l| &l[..])).unwrap(),
        provenance: Provenance {
            dataset: "synthetic tiny".into(),
            iterations: 3,
            train_seconds: 1.5,
            notes: "crates/train/tests/export.rs".into(),
            ..Default::default()
        },
        expression_bank: vec![
            ExpressionCode::new("neutral", 0, vec![0.0; f.config.z_dim]),
            ExpressionCode::new("smile", 4, vec![0.25; f.config.z_dim]),
        ],
        expression,
    }
}

const TOL: f64 = 1e-4;

// ---- tests ----

#[test]
fn decoders_onnx_matches_burn() {
    let Some(env) = runtime("decoders_onnx_matches_burn") else {
        return;
    };
    for (variant, untied, seed) in [
        (AppearanceVariant::Ours, true, 1),
        (AppearanceVariant::Ours, false, 2),
        (AppearanceVariant::Nl, true, 3),
        (AppearanceVariant::Nl, false, 4),
    ] {
        let f = fixture(variant, untied, seed);
        let bytes = decoders_onnx(&f.model, &f.config).unwrap();
        let mut s = session(env, &bytes);
        let x = inputs(&f.config, 2);
        let want = burn_outputs(&f, &x);
        let got = onnx_outputs(&mut s, &x);
        assert_eq!(got.len(), 4, "outputs: {:?}", got.keys());
        // The comparison can fail: another model's burn outputs differ.
        let other = burn_outputs(&fixture(variant, untied, seed + 100), &x);
        for name in [OUTPUT_TRANSFORMS, OUTPUT_OPACITY, OUTPUT_RGB] {
            assert!(rel_err(name, &got[name], &other[name]) > 1e-2, "{name}");
        }
        for (name, w) in &want {
            let e = rel_err(name, &got[name], w);
            eprintln!(
                "{variant:?} untied={untied}: {name} {:?}: max relative error {e:.2e}",
                w.dims
            );
            assert!(
                e <= TOL,
                "{variant:?} untied={untied}: {name}: {e:.3e} > {TOL}"
            );
        }
    }
}

/// `rgb(a l1 + b l2) = a rgb(l1) + b rgb(l2)` for the ONNX decoders of the
/// `ours` variant; the other outputs do not depend on the light; a batch of
/// one gives item 0 of a batch of two (the batch is symbolic).
#[test]
fn onnx_rgb_is_linear_in_light() {
    let Some(env) = runtime("onnx_rgb_is_linear_in_light") else {
        return;
    };
    let f = fixture(AppearanceVariant::Ours, true, 5);
    let mut s = session(env, &decoders_onnx(&f.model, &f.config).unwrap());
    let x1 = inputs(&f.config, 2);
    let mut x2 = inputs(&f.config, 2);
    x2.z = x1.z.clone();
    x2.view = x1.view.clone();
    let (a, b) = (0.7f32, -1.3f32);
    let mix = Inputs {
        z: x1.z.clone(),
        light: x1.light.combine(a, &x2.light, b),
        view: x1.view.clone(),
    };
    let (o1, o2, om) = (
        onnx_outputs(&mut s, &x1),
        onnx_outputs(&mut s, &x2),
        onnx_outputs(&mut s, &mix),
    );
    let e = rel_err(
        "rgb",
        &om[OUTPUT_RGB],
        &o1[OUTPUT_RGB].combine(a, &o2[OUTPUT_RGB], b),
    );
    eprintln!("linearity: max relative error {e:.2e}");
    assert!(e <= 1e-5, "rgb is not linear in light: {e:.3e}");
    for name in [OUTPUT_VERTICES, OUTPUT_TRANSFORMS, OUTPUT_OPACITY] {
        assert!(
            rel_err(name, &om[name], &o1[name]) <= 1e-6,
            "{name} depends on light"
        );
    }
    // Batch of one.
    let row = |d: &Dense| {
        let n = d.data.len() / d.dims[0];
        let mut dims = d.dims.clone();
        dims[0] = 1;
        Dense {
            dims,
            data: d.data[..n].to_vec(),
        }
    };
    let one = Inputs {
        z: row(&x1.z),
        light: row(&x1.light),
        view: row(&x1.view),
    };
    let o = onnx_outputs(&mut s, &one);
    for (name, v) in &o {
        assert!(
            rel_err(name, v, &row(&o1[name])) <= 1e-5,
            "{name}: batch of one"
        );
    }
}

/// The expression MLP (burn `Linear`s with LeakyReLU) as `expression.onnx`.
fn expression_mlp(n_in: usize, z_dim: usize) -> Vec<Linear> {
    let device = device();
    vec![
        LinearConfig::new(n_in, 24).init(&device),
        LinearConfig::new(24, 24).init(&device),
        LinearConfig::new(24, z_dim).init(&device),
    ]
}

fn mlp_forward(layers: &[Linear], slope: f64, x: Tensor<2>) -> Tensor<2> {
    let mut h = x;
    for (i, l) in layers.iter().enumerate() {
        h = l.forward(h);
        if i + 1 < layers.len() {
            h = leaky_relu(h, slope);
        }
    }
    h
}

#[test]
fn package_round_trip_with_expression_model() {
    let Some(env) = runtime("package_round_trip_with_expression_model") else {
        return;
    };
    let f = fixture(AppearanceVariant::Ours, true, 6);
    let blendshapes: Vec<String> = ["jawOpen", "mouthSmileLeft", "mouthSmileRight", "browUp"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let layers = expression_mlp(blendshapes.len(), f.config.z_dim);
    let mlp = Mlp {
        layers: &layers,
        leaky_slope: 0.2,
    };
    let spec = spec(
        &f,
        Some(ExpressionExport {
            mlp,
            blendshapes: blendshapes.clone(),
            source: ExpressionSource::Tracker,
        }),
    );
    let dir = std::env::temp_dir().join(format!("travatar-export-test-{}", std::process::id()));
    let path = dir.join("tiny.travatar");
    let written = export_package(&f.model, &spec, &path).unwrap();
    let back = Package::read(&path).unwrap();
    assert_eq!(back, written);
    let m = &back.manifest;
    assert_eq!(m.config, f.config);
    assert_eq!(
        m.expression.as_ref().unwrap().source,
        ExpressionSource::Tracker
    );
    assert_eq!(m.lights.count, f.config.n_lights);
    assert!(m.provenance.exporter.starts_with("travatar-train "));
    assert_eq!(m.provenance.exported_at.len(), 20);
    assert_eq!(
        back.template_mesh(&path).unwrap().n_vertices(),
        f.config.n_mesh
    );

    // The ONNX graphs declare exactly the manifest's tensors.
    for (bytes, file) in [
        (&back.decoders, &m.decoders),
        (
            back.expression.as_ref().unwrap(),
            &m.expression.as_ref().unwrap().onnx,
        ),
    ] {
        let g = travatar_onnx::decode(bytes).unwrap().graph.unwrap();
        let specs = |vs: &[travatar_onnx::proto::ValueInfoProto]| -> Vec<TensorSpec> {
            vs.iter()
                .map(|v| TensorSpec {
                    name: v.name.clone().unwrap(),
                    shape: v
                        .r#type
                        .as_ref()
                        .and_then(|t| t.tensor_type.as_ref())
                        .and_then(|t| t.shape.as_ref())
                        .unwrap()
                        .dim
                        .iter()
                        .map(|d| match (&d.dim_value, &d.dim_param) {
                            (Some(n), _) => DimSpec::Fixed(*n as usize),
                            (None, Some(s)) => DimSpec::Sym(s.clone()),
                            _ => panic!("unknown dim"),
                        })
                        .collect(),
                })
                .collect()
        };
        assert_eq!(specs(&g.input), file.inputs, "{} inputs", file.file);
        assert_eq!(specs(&g.output), file.outputs, "{} outputs", file.file);
        interface::check_tensors(&file.file, "input", &file.inputs, &specs(&g.input)).unwrap();
    }

    // The decoders read back from the package still match burn.
    let mut s = session(env, &back.decoders);
    let x = inputs(&f.config, 2);
    let want = burn_outputs(&f, &x);
    let got = onnx_outputs(&mut s, &x);
    for (name, w) in &want {
        assert!(rel_err(name, &got[name], w) <= TOL, "{name}");
    }

    // expression.onnx against the burn MLP.
    let mut s = session(env, back.expression.as_ref().unwrap());
    let device = device();
    let w = random(
        &[2, blendshapes.len()],
        Distribution::Uniform(0.0, 1.0),
        &device,
    );
    let want = dense(mlp_forward(&layers, 0.2, tensor(&w, &device)));
    let got = run(&mut s, &[(INPUT_BLENDSHAPES, &w)]);
    let e = rel_err("z", &got[OUTPUT_Z], &want);
    eprintln!("expression.onnx: max relative error {e:.2e}");
    assert!(e <= TOL, "expression: {e:.3e}");

    // A folder package holds the same.
    let folder = dir.join("tiny-folder");
    export_package_as(&f.model, &spec, &folder, PackageForm::Folder).unwrap();
    let from_folder = Package::read(&folder).unwrap();
    assert_eq!(from_folder.decoders, back.decoders);
    assert_eq!(from_folder.manifest.layout, back.manifest.layout);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Rewrites `entry` of the zip at `path` (`None` removes it).
fn rewrite_zip(path: &std::path::Path, entry: &str, new: Option<Vec<u8>>) {
    use std::io::{Read, Write};
    let bytes = std::fs::read(path).unwrap();
    let mut zin = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for i in 0..zin.len() {
        let mut f = zin.by_index(i).unwrap();
        let name = f.name().to_string();
        let mut data = Vec::new();
        f.read_to_end(&mut data).unwrap();
        if name == entry {
            match &new {
                Some(n) => data = n.clone(),
                None => continue,
            }
        }
        w.start_file(name, zip::write::FileOptions::default())
            .unwrap();
        w.write_all(&data).unwrap();
    }
    std::fs::write(path, w.finish().unwrap().into_inner()).unwrap();
}

#[test]
fn reader_refuses_edited_exports() {
    let f = fixture(AppearanceVariant::Ours, true, 7);
    let spec = spec(&f, None);
    let dir = std::env::temp_dir().join(format!("travatar-export-refuse-{}", std::process::id()));
    let path = dir.join("edited.travatar");
    let fresh = || {
        export_package(&f.model, &spec, &path).unwrap();
    };
    let manifest = |edit: &dyn Fn(&mut serde_json::Value)| {
        let p = Package::read(&path).unwrap();
        let mut v = serde_json::to_value(&p.manifest).unwrap();
        edit(&mut v);
        rewrite_zip(&path, MANIFEST_FILE, Some(serde_json::to_vec(&v).unwrap()));
    };
    let refused = || {
        let e = Package::read(&path).unwrap_err().to_string();
        eprintln!("refused: {e}");
        e
    };
    fresh();
    manifest(&|v| v["lights"]["count"] = 15.into());
    assert!(refused().contains("lights.count = 15 but config.n_lights = 16"));
    fresh();
    manifest(&|v| v["decoders"]["outputs"][0]["shape"][1] = 7.into());
    let e = refused();
    assert!(
        e.contains("decoders.outputs[0] `vertices` has shape [B, 7, 3]"),
        "{e}"
    );
    fresh();
    manifest(&|v| v["version"] = 0.into());
    assert!(refused().contains("version 0 is not supported"));
    fresh();
    rewrite_zip(&path, DECODERS_FILE, None);
    assert!(refused().contains("decoders.onnx is missing from the package"));
    fresh();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 30]).unwrap();
    assert!(refused().contains("not a readable zip archive"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// ONNX's checker (`full_check`, strict shape inference) on the exported
/// files, when `TRAVATAR_ONNX_PYTHON` names a Python with the `onnx`
/// package (as `travatar-onnx`'s checker test); a note and a pass otherwise.
#[test]
fn onnx_checker_accepts_the_exports() {
    let Some(python) = std::env::var_os("TRAVATAR_ONNX_PYTHON") else {
        eprintln!("note: skipping the ONNX checker: TRAVATAR_ONNX_PYTHON is not set");
        return;
    };
    let dir = std::env::temp_dir().join(format!("travatar-export-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut paths = vec![];
    for (variant, untied) in [
        (AppearanceVariant::Ours, true),
        (AppearanceVariant::Nl, false),
    ] {
        let f = fixture(variant, untied, 9);
        let p = dir.join(format!("decoders-{variant:?}.onnx"));
        std::fs::write(&p, decoders_onnx(&f.model, &f.config).unwrap()).unwrap();
        paths.push(p);
    }
    let layers = expression_mlp(5, 16);
    let mlp = Mlp {
        layers: &layers,
        leaky_slope: 0.2,
    };
    let p = dir.join("expression.onnx");
    std::fs::write(&p, expression_onnx(&mlp, 5, &AvatarConfig::tiny()).unwrap()).unwrap();
    paths.push(p);
    let script = "import sys, onnx\n\
        for p in sys.argv[1:]:\n\
        \x20   onnx.checker.check_model(p, full_check=True)\n\
        \x20   onnx.shape_inference.infer_shapes(onnx.load(p), check_type=True, strict_mode=True)\n\
        \x20   print('ok', p)\n";
    let out = std::process::Command::new(python)
        .arg("-c")
        .arg(script)
        .args(&paths)
        .output()
        .expect("running TRAVATAR_ONNX_PYTHON");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(
        out.status.success(),
        "ONNX's checker refused an export:\n{text}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn export_refuses_mismatched_inputs() {
    let f = fixture(AppearanceVariant::Ours, true, 8);
    // A config that is not the model's.
    let mut other = f.config.clone();
    other.n_lights = 12;
    let e = decoders_onnx(&f.model, &other).unwrap_err().to_string();
    assert!(
        e.contains("the model's appearance decoder's light count is 16 but config.n_lights = 12"),
        "{e}"
    );
    let mut nl = f.config.clone();
    nl.appearance = AppearanceVariant::Nl;
    let e = decoders_onnx(&f.model, &nl).unwrap_err().to_string();
    assert!(
        e.contains("appearance decoder is ours but config.appearance = Nl"),
        "{e}"
    );
    // A template mesh that is not the model's template.
    let mut moved = f.mesh.clone();
    moved.positions[5].x += 1.0;
    let mut s = spec(&f, None);
    s.template = &moved;
    let e = build_package(&f.model, &s).unwrap_err().to_string();
    assert!(
        e.contains("differs from the template mesh") && e.contains("vertex 5"),
        "{e}"
    );
    // Lights of another rig.
    let mut s = spec(&f, None);
    s.lights.count = 3;
    s.lights.directions.truncate(3);
    let e = build_package(&f.model, &s).unwrap_err().to_string();
    assert!(
        e.contains("lights.count = 3 but config.n_lights = 16"),
        "{e}"
    );
    // An expression model of the wrong width.
    let layers = expression_mlp(3, f.config.z_dim);
    let mut s = spec(&f, None);
    s.expression = Some(ExpressionExport {
        mlp: Mlp {
            layers: &layers,
            leaky_slope: 0.2,
        },
        blendshapes: vec!["a".into(), "b".into()],
        source: ExpressionSource::Blendshapes,
    });
    let e = build_package(&f.model, &s).unwrap_err().to_string();
    assert!(
        e.contains("maps 3 -> 16, but there are 2 blendshapes"),
        "{e}"
    );
}
