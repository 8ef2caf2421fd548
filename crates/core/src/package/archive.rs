//! Reading and writing a package: a zip file or a folder holding the same
//! files. See the module docs of [`super`] for what is checked.

use super::manifest::{FORMAT_NAME, Manifest};
use super::validate::version_message;
use super::{MANIFEST_FILE, PackageForm};
use crate::mesh::{Mesh, load_gltf, save_glb};
use crate::{Error, Result, io};
use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A package in memory: the manifest and the bytes of its files.
#[derive(Clone, Debug, PartialEq)]
pub struct Package {
    /// `manifest.json`.
    pub manifest: Manifest,
    /// `decoders.onnx` (the file named by `manifest.decoders.file`).
    pub decoders: Vec<u8>,
    /// `expression.onnx`, present exactly when `manifest.expression` is.
    pub expression: Option<Vec<u8>>,
    /// `template.glb`.
    pub template: Vec<u8>,
}

impl Package {
    /// Checks the manifest ([`Manifest::problems`]) and that the files
    /// agree with it: the ONNX files are there and not empty, and the
    /// template's vertex and triangle counts are those declared.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let mut p = self.manifest.problems();
        if self.decoders.is_empty() {
            p.push(format!("{} is empty", self.manifest.decoders.file));
        }
        match (&self.manifest.expression, &self.expression) {
            (Some(e), None) => p.push(format!(
                "the manifest declares {} but the package has no such file",
                e.onnx.file
            )),
            (None, Some(_)) => p.push(
                "an expression model is given but the manifest has no `expression` entry".into(),
            ),
            (Some(e), Some(b)) if b.is_empty() => p.push(format!("{} is empty", e.onnx.file)),
            _ => {}
        }
        let t = &self.manifest.template;
        match glb_counts(&self.template) {
            Err(e) => p.push(format!("{}: {e}", t.file)),
            Ok((v, f)) => {
                if v != t.n_vertices {
                    p.push(format!(
                        "{} has {v} vertices but template.n_vertices = {}",
                        t.file, t.n_vertices
                    ));
                }
                if f != t.n_triangles {
                    p.push(format!(
                        "{} has {f} triangles but template.n_triangles = {}",
                        t.file, t.n_triangles
                    ));
                }
            }
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(p.join("; "))
        }
    }

    /// Writes the package to `path` as a zip file or a folder, after
    /// [`Package::validate`]. Atomic: the zip is written to a temporary file
    /// and renamed; a folder is filled under a temporary name and renamed,
    /// replacing an earlier package folder (a folder that holds files but no
    /// `manifest.json` is refused, not overwritten).
    pub fn write(&self, path: &Path, form: PackageForm) -> Result<()> {
        self.validate()
            .map_err(|e| Error::invalid(format!("{}: package not written: {e}", path.display())))?;
        let manifest = serde_json::to_vec_pretty(&self.manifest).expect("the manifest serialises");
        let files = self.files(&manifest);
        match form {
            PackageForm::Zip => {
                if path.is_dir() {
                    return Err(Error::invalid(format!(
                        "{}: is a folder; remove it or write the package as a folder",
                        path.display()
                    )));
                }
                let bytes = zip_bytes(&files).map_err(|e| Error::io(path, e))?;
                io::write_atomic(path, &bytes)
            }
            PackageForm::Folder => write_folder(path, &files),
        }
    }

    /// `(name, bytes, compress)` in archive order.
    fn files<'a>(&'a self, manifest: &'a [u8]) -> Vec<(&'a str, &'a [u8], bool)> {
        let m = &self.manifest;
        let mut f = vec![
            (MANIFEST_FILE, manifest, true),
            (m.decoders.file.as_str(), self.decoders.as_slice(), false),
        ];
        if let (Some(e), Some(b)) = (&m.expression, &self.expression) {
            f.push((e.onnx.file.as_str(), b.as_slice(), false));
        }
        f.push((m.template.file.as_str(), self.template.as_slice(), true));
        f
    }

    /// Reads and validates the package at `path` (a folder, or else a zip
    /// file). Errors name the package, the file in it and the field or
    /// tensor that is wrong.
    pub fn read(path: &Path) -> Result<Package> {
        if path.is_dir() {
            Package::from_source(path, Source::Folder(path.to_path_buf()))
        } else {
            Package::from_zip_bytes(path, io::read(path)?)
        }
    }

    /// Reads and validates a zipped package held in memory (an engine's
    /// asset bytes); `name` (a path or asset path) names it in errors, which
    /// are those of [`Package::read`].
    pub fn from_zip_bytes(name: &Path, bytes: Vec<u8>) -> Result<Package> {
        let zip = zip::ZipArchive::new(Cursor::new(bytes)).map_err(|e| {
            Error::format(
                name,
                format!(
                    "not a readable zip archive ({e}); a .travatar package is a zip file \
                     or a folder"
                ),
            )
        })?;
        Package::from_source(name, Source::Zip(Box::new(zip)))
    }

    fn from_source(path: &Path, mut source: Source) -> Result<Package> {
        let fail = |m: String| Error::format(path, m);
        let manifest_bytes = source.get(MANIFEST_FILE).map_err(fail)?;
        let manifest = parse_manifest(&manifest_bytes).map_err(fail)?;
        manifest
            .validate()
            .map_err(|e| fail(format!("{MANIFEST_FILE}: {e}")))?;
        let decoders = source.get(&manifest.decoders.file).map_err(fail)?;
        let expression = match &manifest.expression {
            Some(e) => Some(source.get(&e.onnx.file).map_err(fail)?),
            None => None,
        };
        let template = source.get(&manifest.template.file).map_err(fail)?;
        let package = Package {
            manifest,
            decoders,
            expression,
            template,
        };
        package.validate().map_err(fail)?;
        Ok(package)
    }

    /// The template mesh (millimetres), parsed from `template.glb`.
    pub fn template_mesh(&self) -> Result<Mesh> {
        let tmp = TempFile::new("glb");
        io::write_atomic(&tmp.0, &self.template)?;
        load_gltf(&tmp.0).map_err(|e| {
            Error::invalid(format!(
                "{}: {}",
                self.manifest.template.file,
                e.to_string().replace(&tmp.0.display().to_string(), "")
            ))
        })
    }
}

/// The bytes of `mesh` as a `.glb` (what [`save_glb`] writes).
pub fn glb_bytes(mesh: &Mesh) -> Result<Vec<u8>> {
    let tmp = TempFile::new("glb");
    save_glb(mesh, &tmp.0)?;
    io::read(&tmp.0)
}

/// Parses `manifest.json`, checking `format` and `version` before the
/// fields (so a newer version is reported as such, not as unknown fields).
pub fn parse_manifest(bytes: &[u8]) -> std::result::Result<Manifest, String> {
    let value: serde_json::Value = serde_json::from_slice(bytes)
        .map_err(|e| format!("{MANIFEST_FILE} is not valid JSON: {e}"))?;
    match value.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT_NAME) => {}
        Some(other) => {
            return Err(format!(
                "{MANIFEST_FILE}: format is {other:?}, expected {FORMAT_NAME:?}"
            ));
        }
        None => {
            return Err(format!(
                "{MANIFEST_FILE}: no `format` string (expected {FORMAT_NAME:?})"
            ));
        }
    }
    match value.get("version").and_then(|v| v.as_u64()) {
        Some(v) if v == super::FORMAT_VERSION as u64 => {}
        Some(v) => return Err(format!("{MANIFEST_FILE}: {}", version_message(v))),
        None => {
            return Err(format!(
                "{MANIFEST_FILE}: no integer `version` (expected {})",
                super::FORMAT_VERSION
            ));
        }
    }
    serde_json::from_slice(bytes).map_err(|e| format!("{MANIFEST_FILE}: {e}"))
}

enum Source {
    Folder(PathBuf),
    Zip(Box<zip::ZipArchive<Cursor<Vec<u8>>>>),
}

impl Source {
    fn get(&mut self, name: &str) -> std::result::Result<Vec<u8>, String> {
        match self {
            Source::Folder(dir) => {
                let p = dir.join(name);
                if !p.is_file() {
                    return Err(format!("{name} is missing from the package folder"));
                }
                std::fs::read(&p).map_err(|e| format!("{name}: {e}"))
            }
            Source::Zip(zip) => {
                let mut f = zip.by_name(name).map_err(|e| match e {
                    zip::result::ZipError::FileNotFound => {
                        format!("{name} is missing from the package")
                    }
                    e => format!("{name}: {e}"),
                })?;
                let mut out = Vec::with_capacity(f.size() as usize);
                f.read_to_end(&mut out)
                    .map_err(|e| format!("{name}: corrupt entry in the zip archive ({e})"))?;
                Ok(out)
            }
        }
    }
}

fn zip_bytes(files: &[(&str, &[u8], bool)]) -> std::io::Result<Vec<u8>> {
    use zip::CompressionMethod::{Deflated, Stored};
    let total: usize = files.iter().map(|f| f.1.len()).sum();
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::with_capacity(total + 4096)));
    for (name, bytes, compress) in files {
        let options = zip::write::FileOptions::default()
            .compression_method(if *compress { Deflated } else { Stored })
            .large_file(bytes.len() >= u32::MAX as usize);
        w.start_file(*name, options)?;
        w.write_all(bytes)?;
    }
    Ok(w.finish()?.into_inner())
}

fn write_folder(path: &Path, files: &[(&str, &[u8], bool)]) -> Result<()> {
    if path.is_file() {
        return Err(Error::invalid(format!(
            "{}: is a file; remove it or write the package as a zip",
            path.display()
        )));
    }
    if path.is_dir() {
        let nonempty = std::fs::read_dir(path)
            .map_err(|e| Error::io(path, e))?
            .next()
            .is_some();
        if nonempty && !path.join(MANIFEST_FILE).is_file() {
            return Err(Error::invalid(format!(
                "{}: a folder that is not a package (no {MANIFEST_FILE}); not overwritten",
                path.display()
            )));
        }
    }
    let parent = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::invalid(format!("{}: not a folder name", path.display())))?
        .to_string_lossy()
        .into_owned();
    std::fs::create_dir_all(&parent).map_err(|e| Error::io(&parent, e))?;
    let pid = std::process::id();
    let tmp = parent.join(format!(".{name}.tmp-{pid}"));
    let old = parent.join(format!(".{name}.old-{pid}"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let filled = (|| -> Result<()> {
        for (f, bytes, _) in files {
            io::write_atomic(&tmp.join(f), bytes)?;
        }
        Ok(())
    })();
    if let Err(e) = filled {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let had_old = path.is_dir();
    if had_old {
        let _ = std::fs::remove_dir_all(&old);
        std::fs::rename(path, &old).map_err(|e| Error::io(path, e))?;
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        if had_old {
            let _ = std::fs::rename(&old, path);
        }
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(Error::io(path, e));
    }
    if had_old {
        let _ = std::fs::remove_dir_all(&old);
    }
    Ok(())
}

/// Vertex and triangle counts of a `.glb`'s first mesh, counted as
/// [`load_gltf`] merges its primitives.
fn glb_counts(bytes: &[u8]) -> std::result::Result<(usize, usize), String> {
    let g = gltf::Gltf::from_slice(bytes).map_err(|e| format!("not a valid glTF file: {e}"))?;
    let mesh = g
        .document
        .meshes()
        .next()
        .ok_or_else(|| "the file has no mesh".to_string())?;
    let (mut v, mut f) = (0, 0);
    for prim in mesh.primitives() {
        let n = prim
            .get(&gltf::Semantic::Positions)
            .map(|a| a.count())
            .ok_or_else(|| format!("primitive {}: POSITION is missing", prim.index()))?;
        v += n;
        f += prim.indices().map_or(n, |a| a.count()) / 3;
    }
    Ok((v, f))
}

/// A file in the temporary folder, removed on drop.
struct TempFile(PathBuf);

impl TempFile {
    fn new(ext: &str) -> TempFile {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        TempFile(
            std::env::temp_dir().join(format!("travatar-package-{}-{n}.{ext}", std::process::id())),
        )
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
