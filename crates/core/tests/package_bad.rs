//! Bad packages, made from the plugin's fixture (`tests/data/tiny.travatar`):
//! truncated and corrupt zips, random bytes, zip bombs (a file past the size
//! limit, a file whose declared size lies, too many entries) and tensor
//! shapes that disagree with the config. Each is refused with a message
//! naming the package and the file.

use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};
use travatar_core::package::{
    DECODERS_FILE, MANIFEST_FILE, Package, PackageForm, ReadLimits, TEMPLATE_FILE,
};

fn fixture() -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/tiny.travatar");
    std::fs::read(p).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-package-bad-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// The fixture's files, `(name, bytes)` in archive order.
fn members() -> Vec<(String, Vec<u8>)> {
    let mut z = zip::ZipArchive::new(Cursor::new(fixture())).unwrap();
    (0..z.len())
        .map(|i| {
            let mut f = z.by_index(i).unwrap();
            let mut data = Vec::new();
            f.read_to_end(&mut data).unwrap();
            (f.name().to_string(), data)
        })
        .collect()
}

/// A zip of `files`, every one deflated.
fn zip_of(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
    for (name, data) in files {
        let o =
            zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        w.start_file(name.as_str(), o).unwrap();
        w.write_all(data).unwrap();
    }
    w.finish().unwrap().into_inner()
}

/// The fixture with `name`'s bytes replaced.
fn with_member(name: &str, data: Vec<u8>) -> Vec<u8> {
    let mut m = members();
    m.iter_mut().find(|(n, _)| n == name).unwrap().1 = data;
    zip_of(&m)
}

/// Sets the uncompressed size that `name`'s central directory entry
/// declares (what a reader sees before inflating).
fn declare_size(zip: &mut [u8], name: &str, size: u32) {
    let mut i = 0;
    while i + 46 <= zip.len() {
        if zip[i..i + 4] == [0x50, 0x4b, 0x01, 0x02] {
            let n = u16::from_le_bytes([zip[i + 28], zip[i + 29]]) as usize;
            if &zip[i + 46..i + 46 + n] == name.as_bytes() {
                zip[i + 24..i + 28].copy_from_slice(&size.to_le_bytes());
                return;
            }
        }
        i += 1;
    }
    panic!("{name} not in the central directory");
}

fn refused(bytes: Vec<u8>, limits: &ReadLimits) -> String {
    let e = Package::from_zip_bytes_limited(Path::new("bad/avatar.travatar"), bytes, limits)
        .unwrap_err()
        .to_string();
    eprintln!("refused: {e}");
    assert!(e.contains("bad/avatar.travatar"), "{e}");
    e
}

#[test]
fn the_fixture_reads_within_the_default_limits() {
    let p = Package::from_zip_bytes(Path::new("tiny.travatar"), fixture()).unwrap();
    assert!(!p.decoders.is_empty());
    // And again from a re-zipped copy (the helpers here write valid zips).
    Package::from_zip_bytes(Path::new("copy.travatar"), zip_of(&members())).unwrap();
}

#[test]
fn truncated_corrupt_and_random_archives_are_refused() {
    let good = fixture();
    let d = ReadLimits::DEFAULT;
    for cut in [0, 1, 100, good.len() / 2, good.len() - 1] {
        let e = refused(good[..cut].to_vec(), &d);
        assert!(
            e.contains("not a readable zip archive"),
            "cut at {cut}: {e}"
        );
    }
    // Random bytes (a fixed generator, so the test is reproducible).
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let noise: Vec<u8> = (0..100_000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    let e = refused(noise, &d);
    assert!(e.contains("not a readable zip archive"), "{e}");
    // A deflated member whose bytes are damaged: the error names it.
    let mut z = zip_of(&members());
    let at = z
        .windows(MANIFEST_FILE.len())
        .position(|w| w == MANIFEST_FILE.as_bytes())
        .unwrap();
    for b in &mut z[at + MANIFEST_FILE.len() + 40..at + MANIFEST_FILE.len() + 200] {
        *b ^= 0x5a;
    }
    let e = refused(z, &d);
    assert!(e.contains(MANIFEST_FILE), "{e}");
}

#[test]
fn a_file_past_the_size_limit_is_refused_before_it_inflates() {
    // 8 MiB of zeros deflate to a few KiB.
    let bomb = with_member(DECODERS_FILE, vec![0; 8 << 20]);
    assert!(bomb.len() < 1 << 20);
    let limits = ReadLimits {
        member_bytes: 4 << 20,
        ..ReadLimits::DEFAULT
    };
    let e = refused(bomb.clone(), &limits);
    assert!(
        e.contains(DECODERS_FILE)
            && e.contains("8388608 bytes")
            && e.contains("limit of 4194304 bytes per file"),
        "{e}"
    );
    // The total over the files read.
    let limits = ReadLimits {
        total_bytes: 6 << 20,
        ..ReadLimits::DEFAULT
    };
    let e = refused(bomb, &limits);
    assert!(
        e.contains(DECODERS_FILE) && e.contains("limit of 6291456 bytes for a whole package"),
        "{e}"
    );
    // A declared size past the default limit (2 GiB): refused from the
    // directory alone.
    let mut z = zip_of(&members());
    declare_size(&mut z, TEMPLATE_FILE, 0x7fff_ffff);
    let e = refused(z, &ReadLimits::DEFAULT);
    assert!(
        e.contains(TEMPLATE_FILE) && e.contains("2147483647 bytes") && e.contains("per file"),
        "{e}"
    );
}

#[test]
fn a_file_that_inflates_past_its_declared_size_is_cut_off() {
    let mut bomb = with_member(DECODERS_FILE, vec![0; 8 << 20]);
    declare_size(&mut bomb, DECODERS_FILE, 100);
    let e = refused(bomb, &ReadLimits::DEFAULT);
    assert!(
        e.contains(DECODERS_FILE) && e.contains("holds more than the 100 bytes it declares"),
        "{e}"
    );
}

#[test]
fn too_many_entries_are_refused() {
    let mut m = members();
    for i in 0..61 {
        m.push((format!("extra-{i}.txt"), vec![b'x']));
    }
    let e = refused(zip_of(&m), &ReadLimits::DEFAULT);
    assert!(e.contains("65 entries") && e.contains("limit of 64"), "{e}");
    m.pop();
    Package::from_zip_bytes(Path::new("64.travatar"), zip_of(&m)).unwrap();
}

#[test]
fn limits_apply_to_folders_and_files_too() {
    let p = Package::from_zip_bytes(Path::new("tiny.travatar"), fixture()).unwrap();
    let dir = tmp("folder");
    p.write(&dir, PackageForm::Folder).unwrap();
    let small = ReadLimits {
        member_bytes: 500_000,
        ..ReadLimits::DEFAULT
    };
    let e = Package::read_limited(&dir, &small).unwrap_err().to_string();
    assert!(
        e.contains(DECODERS_FILE) && e.contains("limit of 500000 bytes per file"),
        "{e}"
    );
    assert_eq!(Package::read(&dir).unwrap(), p);
    let file = tmp("file.travatar");
    std::fs::write(&file, fixture()).unwrap();
    let tiny = ReadLimits {
        total_bytes: 1000,
        ..ReadLimits::DEFAULT
    };
    let e = Package::read_limited(&file, &tiny).unwrap_err().to_string();
    assert!(
        e.contains("file.travatar") && e.contains("limit of 1000 bytes"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn tensor_shapes_that_disagree_with_the_config_are_refused() {
    let m = members();
    let manifest = &m.iter().find(|(n, _)| n == MANIFEST_FILE).unwrap().1;
    let mut v: serde_json::Value = serde_json::from_slice(manifest).unwrap();
    v["decoders"]["outputs"][2]["shape"][1] = 7.into();
    let e = refused(
        with_member(MANIFEST_FILE, serde_json::to_vec(&v).unwrap()),
        &ReadLimits::DEFAULT,
    );
    assert!(
        e.contains("decoders.outputs[2] `opacity` has shape [B, 7,") && e.contains("needs"),
        "{e}"
    );
}
