//! Checkpoints of a training run: one file holding everything a run needs to
//! continue exactly where it stopped.
//!
//! # File format (`checkpoint.bin`, version 1)
//!
//! ```text
//! offset  size  content
//! 0       16    magic "TRAVATAR-CKPT\0\0\0"
//! 16      4     format version, u32 little endian (1)
//! 20      4     header length H, u32 LE
//! 24      H     header: JSON (CheckpointMeta: iteration, seed, config,
//!               dataset fingerprint, RNG state, and the blobs' names,
//!               lengths and FNV-1a 64 hashes)
//! 24+H    ...   the blobs, concatenated in header order
//! end-8   8     FNV-1a 64 of every byte before it, u64 LE
//! ```
//!
//! The blobs are burn 0.22 burnpack records: `model`
//! ([`burn::module::Module::into_record`], keyed by module path, carrying the
//! parameter ids) and `optimizer` ([`burn::optim::ModuleOptimizer::to_record`]:
//! Adam's moments and step count per parameter id), plus `template` (the
//! fitted template vertices in model units, `n_mesh * 3` f32 LE; the model
//! holds it as a constant, which burn does not record). Loading restores the
//! parameter ids, so the optimizer state lands on the same parameters.
//!
//! Writes are atomic ([`travatar_core::io::write_atomic`]: temporary file,
//! fsync, rename), so a crash or Ctrl-C during a write leaves the previous
//! checkpoint intact. Reads check the magic, version, lengths and both
//! hashes before anything is decoded; a truncated or altered file is refused
//! with a message that names it and says what is wrong.

use std::path::Path;

use serde::{Deserialize, Serialize};
use travatar_core::config::AvatarConfig;

/// First bytes of a checkpoint file.
pub const MAGIC: &[u8; 16] = b"TRAVATAR-CKPT\0\0\0";
/// The format version this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// 64-bit FNV-1a hash (corruption check, not security).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// What identifies a dataset's training data: a resumed run must see the
/// same frames, lights and cameras in the same order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetFingerprint {
    /// Number of training frames.
    pub frames: usize,
    /// Number of rig lights.
    pub lights: usize,
    /// Camera names and sizes in rig order.
    pub cameras: Vec<(String, u32, u32)>,
    /// FNV-1a 64 (hex) of `rig.json`, `frames.jsonl` and `dataset.json`.
    pub hash: String,
}

/// The RNG state: every random draw of iteration `i` comes from ChaCha8
/// seeded with `seed` on stream `i` (pixels, noise) or on the stream of the
/// epoch (data order), so the state is the seed and the iteration count.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// `chacha8, stream per iteration`.
    pub algorithm: String,
    /// The run's seed.
    pub seed: u64,
    /// The next iteration to draw for.
    pub next_iteration: u64,
}

/// One named blob of a checkpoint.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlobInfo {
    /// Name (`model`, `optimizer`, `template`, ...).
    pub name: String,
    /// Length in bytes.
    pub len: u64,
    /// FNV-1a 64 of the bytes.
    pub fnv1a64: u64,
}

/// The JSON header of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// Iterations completed (the next one to run is this number).
    pub iteration: u64,
    /// The run's configuration (sizes, loss weights, lr).
    pub config: AvatarConfig,
    /// The training data it was fitted on.
    pub dataset: DatasetFingerprint,
    /// Random state.
    pub rng: RngState,
    /// The blobs that follow the header, in order.
    pub blobs: Vec<BlobInfo>,
    /// Program and version that wrote it.
    pub created_by: String,
}

/// A checkpoint in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// The header (its `blobs` are filled in by [`Checkpoint::to_bytes`]).
    pub meta: CheckpointMeta,
    /// Named blobs.
    pub blobs: Vec<(String, Vec<u8>)>,
}

/// Why a checkpoint could not be read.
#[derive(Debug)]
pub struct CheckpointError(pub String);

impl std::fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CheckpointError {}

impl Checkpoint {
    /// The blob called `name`.
    pub fn blob(&self, name: &str) -> Option<&[u8]> {
        self.blobs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
    }

    /// The file's bytes (see the module docs).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut meta = self.meta.clone();
        meta.blobs = self
            .blobs
            .iter()
            .map(|(name, b)| BlobInfo {
                name: name.clone(),
                len: b.len() as u64,
                fnv1a64: fnv1a64(b),
            })
            .collect();
        let header = serde_json::to_vec(&meta).expect("checkpoint header serialises");
        let mut out = Vec::with_capacity(
            32 + header.len() + self.blobs.iter().map(|b| b.1.len()).sum::<usize>(),
        );
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        for (_, b) in &self.blobs {
            out.extend_from_slice(b);
        }
        let h = fnv1a64(&out);
        out.extend_from_slice(&h.to_le_bytes());
        out
    }

    /// Parses and checks a checkpoint; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
        let fail = |m: String| {
            CheckpointError(format!(
                "{}: not a usable checkpoint: {m}; delete it (and start over) or point --out at another run",
                path.display()
            ))
        };
        if bytes.len() < 32 || &bytes[..16] != MAGIC {
            return Err(fail(
                "it does not start with the travatar checkpoint magic (wrong file or truncated)"
                    .into(),
            ));
        }
        let version = u32::from_le_bytes(bytes[16..20].try_into().unwrap());
        if version != FORMAT_VERSION {
            return Err(fail(format!(
                "format version {version}, this program reads version {FORMAT_VERSION}"
            )));
        }
        let body = &bytes[..bytes.len() - 8];
        let stored = u64::from_le_bytes(bytes[bytes.len() - 8..].try_into().unwrap());
        if fnv1a64(body) != stored {
            return Err(fail(format!(
                "checksum mismatch ({} bytes; the file is truncated or corrupt)",
                bytes.len()
            )));
        }
        let hlen = u32::from_le_bytes(bytes[20..24].try_into().unwrap()) as usize;
        if 24 + hlen > body.len() {
            return Err(fail(format!(
                "header length {hlen} runs past the end of the file"
            )));
        }
        let meta: CheckpointMeta = serde_json::from_slice(&body[24..24 + hlen])
            .map_err(|e| fail(format!("header is not valid: {e}")))?;
        let mut at = 24 + hlen;
        let mut blobs = Vec::new();
        for b in &meta.blobs {
            let end = at
                .checked_add(b.len as usize)
                .filter(|e| *e <= body.len())
                .ok_or_else(|| fail(format!("blob {:?} runs past the end of the file", b.name)))?;
            let data = &body[at..end];
            if fnv1a64(data) != b.fnv1a64 {
                return Err(fail(format!("blob {:?} fails its checksum", b.name)));
            }
            blobs.push((b.name.clone(), data.to_vec()));
            at = end;
        }
        if at != body.len() {
            return Err(fail(format!(
                "{} unexpected bytes after the blobs",
                body.len() - at
            )));
        }
        Ok(Checkpoint { meta, blobs })
    }

    /// Writes the checkpoint atomically.
    pub fn save(&self, path: &Path) -> travatar_core::Result<()> {
        travatar_core::io::write_atomic(path, &self.to_bytes())
    }

    /// Reads and checks a checkpoint file.
    pub fn load(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let bytes = std::fs::read(path)
            .map_err(|e| CheckpointError(format!("{}: cannot read: {e}", path.display())))?;
        Checkpoint::from_bytes(&bytes, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        Checkpoint {
            meta: CheckpointMeta {
                iteration: 7,
                config: AvatarConfig::tiny(),
                dataset: DatasetFingerprint {
                    frames: 3,
                    lights: 16,
                    cameras: vec![("a".into(), 32, 24)],
                    hash: "00".into(),
                },
                rng: RngState {
                    algorithm: "chacha8".into(),
                    seed: 1,
                    next_iteration: 7,
                },
                blobs: Vec::new(),
                created_by: "test".into(),
            },
            blobs: vec![("model".into(), vec![1, 2, 3]), ("x".into(), vec![])],
        }
    }

    #[test]
    fn round_trip_and_every_corruption_is_refused() {
        let c = sample();
        let bytes = c.to_bytes();
        let p = Path::new("run/checkpoint.bin");
        let back = Checkpoint::from_bytes(&bytes, p).unwrap();
        assert_eq!(back.blobs, c.blobs);
        assert_eq!(back.meta.iteration, 7);
        assert_eq!(back.blob("model"), Some(&[1u8, 2, 3][..]));
        for cut in [0, 10, 31, bytes.len() / 2, bytes.len() - 1] {
            let e = Checkpoint::from_bytes(&bytes[..cut], p).unwrap_err().0;
            assert!(e.contains("run/checkpoint.bin"), "{e}");
        }
        for i in [3, 17, 30, bytes.len() - 12, bytes.len() - 3] {
            let mut b = bytes.clone();
            b[i] ^= 0x40;
            let e = Checkpoint::from_bytes(&b, p).unwrap_err().0;
            assert!(e.contains("not a usable checkpoint"), "{e}");
        }
    }
}
