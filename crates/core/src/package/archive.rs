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
    /// file) within [`ReadLimits::DEFAULT`]. Errors name the package, the
    /// file in it and the field or tensor that is wrong.
    pub fn read(path: &Path) -> Result<Package> {
        Package::read_limited(path, &ReadLimits::DEFAULT)
    }

    /// [`Package::read`] within `limits`.
    pub fn read_limited(path: &Path, limits: &ReadLimits) -> Result<Package> {
        if path.is_dir() {
            return Package::from_source(path, Source::Folder(path.to_path_buf()), limits);
        }
        let len = std::fs::metadata(path)
            .map_err(|e| Error::io(path, e))?
            .len();
        if len > limits.total_bytes {
            return Err(Error::format(
                path,
                format!(
                    "the file has {len} bytes, over the limit of {} bytes for a whole package",
                    limits.total_bytes
                ),
            ));
        }
        Package::from_zip_bytes_limited(path, io::read(path)?, limits)
    }

    /// Reads and validates a zipped package held in memory (an engine's
    /// asset bytes) within [`ReadLimits::DEFAULT`]; `name` (a path or asset
    /// path) names it in errors, which are those of [`Package::read`].
    pub fn from_zip_bytes(name: &Path, bytes: Vec<u8>) -> Result<Package> {
        Package::from_zip_bytes_limited(name, bytes, &ReadLimits::DEFAULT)
    }

    /// [`Package::from_zip_bytes`] within `limits`.
    pub fn from_zip_bytes_limited(
        name: &Path,
        bytes: Vec<u8>,
        limits: &ReadLimits,
    ) -> Result<Package> {
        if bytes.len() as u64 > limits.total_bytes {
            return Err(Error::format(
                name,
                format!(
                    "the archive has {} bytes, over the limit of {} bytes for a whole package",
                    bytes.len(),
                    limits.total_bytes
                ),
            ));
        }
        let zip = zip::ZipArchive::new(Cursor::new(bytes)).map_err(|e| {
            Error::format(
                name,
                format!(
                    "not a readable zip archive ({e}); a .travatar package is a zip file \
                     or a folder"
                ),
            )
        })?;
        if zip.len() > limits.members {
            return Err(Error::format(
                name,
                format!(
                    "the zip archive has {} entries, over the limit of {} (a package holds \
                     3 or 4 files)",
                    zip.len(),
                    limits.members
                ),
            ));
        }
        Package::from_source(name, Source::Zip(Box::new(zip)), limits)
    }

    fn from_source(path: &Path, source: Source, limits: &ReadLimits) -> Result<Package> {
        let fail = |m: String| Error::format(path, m);
        let mut source = Limited {
            source,
            limits: *limits,
            total: 0,
        };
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

    /// The template mesh (millimetres), parsed from `template.glb`; an error
    /// names `package` (the package's path, as read) and the member.
    pub fn template_mesh(&self, package: &Path) -> Result<Mesh> {
        let tmp = TempFile::new("glb");
        io::write_atomic(&tmp.0, &self.template)?;
        load_gltf(&tmp.0).map_err(|e| {
            let why = e.to_string();
            let why = why
                .strip_prefix(&format!("{}: ", tmp.0.display()))
                .unwrap_or(&why);
            Error::format(package, format!("{}: {why}", self.manifest.template.file))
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

/// How much of a package a reader takes into memory. The declared
/// (uncompressed) size of each file is checked before it is read, and the
/// read itself stops one byte past the declared size, since a zip entry's
/// declared size can lie: a "zip bomb" is refused naming the file and the
/// limit, before it inflates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReadLimits {
    /// Most bytes one file of the package may hold, uncompressed.
    pub member_bytes: u64,
    /// Most bytes the files read may hold together, uncompressed; also the
    /// most bytes the zip archive itself may have.
    pub total_bytes: u64,
    /// Most entries the zip archive may have.
    pub members: usize,
}

impl ReadLimits {
    /// 1 GiB per file (an ONNX file cannot pass 2 GiB without external
    /// data, which a package does not use; the largest exported decoders
    /// are far smaller), 2 GiB in all, 64 zip entries.
    pub const DEFAULT: ReadLimits = ReadLimits {
        member_bytes: 1 << 30,
        total_bytes: 2 << 30,
        members: 64,
    };
}

impl Default for ReadLimits {
    fn default() -> Self {
        ReadLimits::DEFAULT
    }
}

enum Source {
    Folder(PathBuf),
    Zip(Box<zip::ZipArchive<Cursor<Vec<u8>>>>),
}

/// A [`Source`] read within [`ReadLimits`].
struct Limited {
    source: Source,
    limits: ReadLimits,
    /// Bytes read so far.
    total: u64,
}

/// Refuses a file of `declared` bytes that would pass a limit, `total`
/// bytes having been read before.
fn admit(l: &ReadLimits, total: u64, name: &str, declared: u64) -> std::result::Result<(), String> {
    if declared > l.member_bytes {
        return Err(format!(
            "{name}: declares {declared} bytes uncompressed, over the limit of {} bytes \
                 per file",
            l.member_bytes
        ));
    }
    if total.saturating_add(declared) > l.total_bytes {
        return Err(format!(
            "{name}: declares {declared} bytes uncompressed, which with the {} bytes read \
                 before passes the limit of {} bytes for a whole package",
            total, l.total_bytes
        ));
    }
    Ok(())
}

impl Limited {
    fn get(&mut self, name: &str) -> std::result::Result<Vec<u8>, String> {
        let (declared, out) = match &mut self.source {
            Source::Folder(dir) => {
                let p = dir.join(name);
                if !p.is_file() {
                    return Err(format!("{name} is missing from the package folder"));
                }
                let file = std::fs::File::open(&p).map_err(|e| format!("{name}: {e}"))?;
                let declared = file.metadata().map_err(|e| format!("{name}: {e}"))?.len();
                admit(&self.limits, self.total, name, declared)?;
                (
                    declared,
                    read_bounded(file, declared).map_err(|e| format!("{name}: {e}"))?,
                )
            }
            Source::Zip(zip) => {
                let f = zip.by_name(name).map_err(|e| match e {
                    zip::result::ZipError::FileNotFound => {
                        format!("{name} is missing from the package")
                    }
                    e => format!("{name}: {e}"),
                })?;
                let declared = f.size();
                admit(&self.limits, self.total, name, declared)?;
                let out = read_bounded(f, declared)
                    .map_err(|e| format!("{name}: corrupt entry in the zip archive ({e})"))?;
                (declared, out)
            }
        };
        if out.len() as u64 > declared {
            return Err(format!(
                "{name}: holds more than the {declared} bytes it declares (a corrupt or \
                 malicious zip); not read further"
            ));
        }
        self.total += out.len() as u64;
        Ok(out)
    }
}

/// At most `declared + 1` bytes of `r`: one more than declared tells a
/// lying size without inflating the rest.
fn read_bounded(r: impl Read, declared: u64) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(usize::try_from(declared).unwrap_or(0));
    r.take(declared.saturating_add(1)).read_to_end(&mut out)?;
    Ok(out)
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
