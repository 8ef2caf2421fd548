//! Export of a trained [`AvatarModel`] to an avatar package (`*.travatar`,
//! `travatar_core::package`; `docs/package.md`).
//!
//! - [`decoders`]: `decoders.onnx`, the four decoders as one ONNX graph
//!   (the encoder is not exported);
//! - [`mlp`]: an MLP of burn `Linear` layers as ONNX (`expression.onnx`);
//! - [`layers`]: burn layers as ONNX nodes;
//! - [`export_package`]: everything into one package, written atomically;
//! - [`untrained`]: the package of an untrained model, for benchmarks.
//!
//! ```ignore
//! let spec = ExportSpec {
//!     config: &config,
//!     layout: &layout,            // PrimitiveLayout::new(&template, config.prim_grid())
//!     template: &template,        // the template mesh, millimetres
//!     lights: Lights::from_rig(&rig),
//!     light_scale: LightScale::from_light_vectors(frames.iter().map(|f| &f.light[..])).unwrap(),
//!     provenance: Provenance { dataset: "…".into(), iterations, train_seconds, ..Default::default() },
//!     expression_bank: vec![ExpressionCode::new("smile", 12, z)],
//!     expression: None,
//! };
//! export_package(&model, &spec, Path::new("avatar.travatar"))?;
//! ```

pub mod decoders;
pub mod layers;
pub mod mlp;
pub mod run;
pub mod untrained;

pub use decoders::{check_model, decoders_model, decoders_onnx};
pub use mlp::{Mlp, expression_onnx};

use std::path::Path;
use travatar_core::config::AvatarConfig;
use travatar_core::mesh::Mesh;
use travatar_core::package::interface::{
    decoder_inputs, decoder_outputs, expression_inputs, expression_outputs,
};
use travatar_core::package::{
    DECODERS_FILE, DimSpec, EXPRESSION_FILE, ExpressionCode, ExpressionFile, ExpressionSource,
    FORMAT_NAME, FORMAT_VERSION, LightScale, Lights, Manifest, OnnxFile, Package, PackageForm,
    Provenance, TEMPLATE_FILE, TemplateFile, Units, glb_bytes, utc_now,
};
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::{Error, Result};
use travatar_onnx::{Dim, GraphBuilder, Model};

use crate::model::AvatarModel;

/// Largest difference (normalised model units) allowed between the model's
/// template tensor and `template.glb`'s positions / `volradius_mm`.
pub const TEMPLATE_TOLERANCE: f32 = 1e-4;

/// The expression model of a package: an [`Mlp`] from blendshape weights
/// (in the order of `blendshapes`) to `z`.
#[derive(Clone, Debug)]
pub struct ExpressionExport<'a> {
    /// The network.
    pub mlp: Mlp<'a>,
    /// Blendshape names, in input order.
    pub blendshapes: Vec<String>,
    /// What read the weights it was fitted on.
    pub source: ExpressionSource,
}

/// Everything a package holds besides the model's weights.
#[derive(Clone, Debug)]
pub struct ExportSpec<'a> {
    /// The model's sizes (as trained).
    pub config: &'a AvatarConfig,
    /// The primitive layout on the template (`k = config.prim_grid()`).
    pub layout: &'a PrimitiveLayout,
    /// The template mesh in millimetres: its positions divided by
    /// `volradius_mm` must be the model's template tensor.
    pub template: &'a Mesh,
    /// The rig's light directions, rig order (`config.n_lights` of them).
    pub lights: Lights,
    /// What 1.0 of a light meant in the training frames.
    pub light_scale: LightScale,
    /// Dataset, iterations, time, notes. Empty `exported_at` and `exporter`
    /// are filled in (now, `travatar-train <version>`).
    pub provenance: Provenance,
    /// Expression codes of training frames.
    pub expression_bank: Vec<ExpressionCode>,
    /// The blendshape -> `z` model, when the run has one.
    pub expression: Option<ExpressionExport<'a>>,
}

/// The package of `model` in memory (validated as [`Package::read`] would).
pub fn build_package(model: &AvatarModel, spec: &ExportSpec<'_>) -> Result<Package> {
    let config = spec.config;
    check_model(model, config)?;
    check_template(model, spec.template, config)?;
    let decoders = decoders_onnx(model, config)?;
    let (expression_file, expression) = match &spec.expression {
        Some(e) => {
            let bytes = expression_onnx(&e.mlp, e.blendshapes.len(), config)?;
            let file = ExpressionFile {
                onnx: OnnxFile {
                    file: EXPRESSION_FILE.into(),
                    inputs: expression_inputs(e.blendshapes.len()),
                    outputs: expression_outputs(config),
                },
                blendshapes: e.blendshapes.clone(),
                source: e.source,
            };
            (Some(file), Some(bytes))
        }
        None => (None, None),
    };
    let mut provenance = spec.provenance.clone();
    if provenance.exported_at.is_empty() {
        provenance.exported_at = utc_now();
    }
    if provenance.exporter.is_empty() {
        provenance.exporter = format!("travatar-train {}", env!("CARGO_PKG_VERSION"));
    }
    let manifest = Manifest {
        format: FORMAT_NAME.into(),
        version: FORMAT_VERSION,
        config: config.clone(),
        units: Units::of(config),
        lights: spec.lights.clone(),
        light_scale: spec.light_scale,
        decoders: OnnxFile {
            file: DECODERS_FILE.into(),
            inputs: decoder_inputs(config),
            outputs: decoder_outputs(config),
        },
        expression: expression_file,
        template: TemplateFile {
            file: TEMPLATE_FILE.into(),
            n_vertices: spec.template.n_vertices(),
            n_triangles: spec.template.n_triangles(),
        },
        layout: spec.layout.clone(),
        provenance,
        expression_bank: spec.expression_bank.clone(),
    };
    let package = Package {
        manifest,
        decoders,
        expression,
        template: glb_bytes(spec.template)?,
    };
    package
        .validate()
        .map_err(|e| Error::invalid(format!("export: {e}")))?;
    Ok(package)
}

/// Exports `model` to a zip package at `out` (`AVATAR.travatar`),
/// atomically, and returns it.
pub fn export_package(model: &AvatarModel, spec: &ExportSpec<'_>, out: &Path) -> Result<Package> {
    export_package_as(model, spec, out, PackageForm::Zip)
}

/// [`export_package`] as a zip or a folder.
pub fn export_package_as(
    model: &AvatarModel,
    spec: &ExportSpec<'_>,
    out: &Path,
    form: PackageForm,
) -> Result<Package> {
    let package = build_package(model, spec)?;
    package.write(out, form)?;
    Ok(package)
}

/// The model's template tensor against the mesh in millimetres.
fn check_template(model: &AvatarModel, mesh: &Mesh, config: &AvatarConfig) -> Result<()> {
    if mesh.n_vertices() != config.n_mesh {
        return Err(Error::invalid(format!(
            "export: the template mesh has {} vertices but config.n_mesh = {}",
            mesh.n_vertices(),
            config.n_mesh
        )));
    }
    let (_, t) = layers::tensor_values(model.template.clone())?;
    let s = 1.0 / config.volradius_mm;
    // NaN counts as an infinite difference.
    let mut worst = (0.0f32, 0usize);
    for (i, p) in mesh.positions.iter().enumerate() {
        let d = (0..3)
            .map(|c| {
                let e = (t[3 * i + c] - p[c] * s).abs();
                if e.is_nan() { f32::INFINITY } else { e }
            })
            .fold(0.0, f32::max);
        if d > worst.0 {
            worst = (d, i);
        }
    }
    if worst.0 > TEMPLATE_TOLERANCE {
        let i = worst.1;
        return Err(Error::invalid(format!(
            "export: the model's template differs from the template mesh / volradius_mm \
             ({} mm) by {:.3e} model units at vertex {i} (model {:?}, mesh {:?} mm); \
             export the mesh the model was trained with",
            config.volradius_mm,
            worst.0,
            &t[3 * i..3 * i + 3],
            mesh.positions[i]
        )));
    }
    Ok(())
}

/// Core's declared dims as the ONNX writer's.
pub(crate) fn onnx_dims(shape: &[DimSpec]) -> Vec<Dim> {
    shape
        .iter()
        .map(|d| match d {
            DimSpec::Fixed(n) => Dim::Fixed(*n),
            DimSpec::Sym(s) => Dim::Sym(s.clone().into()),
        })
        .collect()
}

pub(crate) fn onnx_error(file: &str, e: travatar_onnx::Error) -> Error {
    Error::invalid(format!("export: writing {file}: {e}"))
}

/// A model of `g` with travatar's producer and format metadata.
pub(crate) fn model_of(g: GraphBuilder, graph: &str) -> Model {
    Model::new(g)
        .producer("travatar-train", env!("CARGO_PKG_VERSION"))
        .model_version(FORMAT_VERSION as i64)
        .metadata("travatar.format", FORMAT_VERSION.to_string())
        .metadata("travatar.graph", graph)
}
