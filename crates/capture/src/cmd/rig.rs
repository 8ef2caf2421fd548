//! `travatar-capture rig`: writes a rig.json, either the paper's light stage
//! (356 lights, 24 cameras; the same as `assets/rigs/lightstage-356.json`) or
//! the cameras of a Multiface KRT file.
//!
//! A KRT holds cameras only, and has no image sizes. A rig needs lights (every
//! light vector is indexed by them), so with `--from-krt` the lights come from
//! `--lights RIG.json` or, without it, from the default 356-light stage; the
//! image size of every camera comes from `--size WxH` (Multiface: 1334x2048),
//! and `--mono` names the monochrome cameras.
//!
//! ```text
//! travatar-capture rig --out rig.json
//! travatar-capture rig --from-krt m--.../KRT --size 1334x2048 --out rig.json
//! travatar-capture rig --from-krt KRT --size 1334x2048 --lights stage.json --out rig.json
//! travatar-capture rig --out rig.json --krt-out KRT     # the stage's cameras as a KRT too
//! ```

use anyhow::{Context, bail};
use std::collections::HashSet;
use std::path::PathBuf;
use travatar_core::rig::{Rig, krt, stage};

/// Arguments of `travatar-capture rig`.
#[derive(clap::Args, Debug)]
pub struct RigArgs {
    /// Where to write the rig.json.
    #[arg(long, value_name = "RIG.json")]
    pub out: PathBuf,
    /// Take the cameras from a Multiface KRT file instead of the default stage.
    #[arg(long, value_name = "KRT")]
    pub from_krt: Option<PathBuf>,
    /// Image size of every KRT camera, WIDTHxHEIGHT in pixels (Multiface:
    /// 1334x2048); needed with --from-krt, since a KRT has no sizes.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Take the lights from this rig.json instead of the default 356-light
    /// stage.
    #[arg(long, value_name = "RIG.json")]
    pub lights: Option<PathBuf>,
    /// Names of the monochrome cameras of the KRT, comma separated.
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    pub mono: Vec<String>,
    /// Also write the rig's cameras as a KRT file.
    #[arg(long, value_name = "KRT")]
    pub krt_out: Option<PathBuf>,
}

/// Parses `WIDTHxHEIGHT`, e.g. `1334x2048`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("expected WIDTHxHEIGHT in pixels, e.g. 1334x2048, got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok((w, h))
}

/// Builds the rig the arguments describe (validated).
pub fn build(args: &RigArgs) -> anyhow::Result<Rig> {
    let mut rig = stage::lightstage();
    if let Some(path) = &args.lights {
        rig.lights = Rig::load(path)?.lights;
    }
    match &args.from_krt {
        Some(path) => {
            let Some((w, h)) = args.size else {
                bail!(
                    "--from-krt needs --size WIDTHxHEIGHT: a KRT file has no image sizes (Multiface: 1334x2048)"
                );
            };
            let cams = krt::read(path)?;
            let mut cameras = krt::to_cameras(&cams, |_| Some((w, h)))
                .with_context(|| format!("{}: cannot use the KRT cameras", path.display()))?;
            let mono: HashSet<&str> = args.mono.iter().map(String::as_str).collect();
            for name in &mono {
                if !cameras.iter().any(|c| c.name == *name) {
                    bail!("--mono: {}: no camera named {name:?}", path.display());
                }
            }
            for c in &mut cameras {
                c.mono = mono.contains(c.name.as_str());
            }
            rig.cameras = cameras;
        }
        None => {
            if args.size.is_some() || !args.mono.is_empty() {
                bail!("--size and --mono apply to --from-krt cameras only");
            }
        }
    }
    rig.validate().map_err(anyhow::Error::msg)?;
    Ok(rig)
}

/// Runs `travatar-capture rig`.
pub fn run(args: RigArgs) -> anyhow::Result<()> {
    let rig = build(&args)?;
    rig.save(&args.out)?;
    if let Some(path) = &args.krt_out {
        krt::write(path, &rig.cameras)?;
    }
    println!(
        "wrote {}: {} lights, {} cameras{}",
        args.out.display(),
        rig.lights.len(),
        rig.cameras.len(),
        args.krt_out
            .as_ref()
            .map(|p| format!(" (cameras also in {})", p.display()))
            .unwrap_or_default()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("travatar-cmd-rig-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn args(out: &Path) -> RigArgs {
        RigArgs {
            out: out.to_path_buf(),
            from_krt: None,
            size: None,
            lights: None,
            mono: vec![],
            krt_out: None,
        }
    }

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("1334x2048"), Ok((1334, 2048)));
        assert_eq!(parse_size("4852X6464"), Ok((4852, 6464)));
        assert!(parse_size("1334").is_err());
        assert!(parse_size("0x5").is_err());
        assert!(parse_size("ax5").is_err());
    }

    #[test]
    fn writes_the_default_stage_and_converts_its_krt_back() {
        let dir = temp_dir("default");
        let out = dir.join("rig.json");
        let krt_path = dir.join("KRT");
        let mut a = args(&out);
        a.krt_out = Some(krt_path.clone());
        run(a).unwrap();
        let rig = Rig::load(&out).unwrap();
        assert_eq!(rig, stage::lightstage());

        // Back from the KRT: all cameras at one size, the mono ones named.
        let out2 = dir.join("from-krt.json");
        let mut a = args(&out2);
        a.from_krt = Some(krt_path.clone());
        a.size = Some((1334, 2048));
        a.lights = Some(out.clone());
        a.mono = vec!["400201".into(), "400208".into()];
        run(a).unwrap();
        let back = Rig::load(&out2).unwrap();
        assert_eq!(back.lights, rig.lights);
        assert_eq!(back.cameras.len(), 24);
        for (b, c) in back.cameras.iter().zip(&rig.cameras) {
            assert_eq!(
                (b.name.as_str(), b.width, b.height),
                (c.name.as_str(), 1334, 2048)
            );
            assert_eq!((b.k, b.r, b.t, b.dist), (c.k, c.r, c.t, c.dist));
            assert_eq!(b.mono, b.name == "400201" || b.name == "400208");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_arguments_say_what_is_wrong() {
        let dir = temp_dir("bad");
        let out = dir.join("rig.json");
        let krt_path = dir.join("KRT");
        krt::write(&krt_path, &stage::cameras()).unwrap();

        let mut a = args(&out);
        a.from_krt = Some(krt_path.clone());
        let m = format!("{:#}", build(&a).unwrap_err());
        assert!(m.contains("--from-krt needs --size"), "{m}");

        a.size = Some((1334, 2048));
        a.mono = vec!["999999".into()];
        let m = format!("{:#}", build(&a).unwrap_err());
        assert!(m.contains("no camera named \"999999\""), "{m}");

        let mut a = args(&out);
        a.size = Some((1, 1));
        assert!(format!("{:#}", build(&a).unwrap_err()).contains("--from-krt cameras only"));

        let mut a = args(&out);
        a.lights = Some(dir.join("missing.json"));
        assert!(format!("{:#}", build(&a).unwrap_err()).contains("missing.json"));

        std::fs::write(&krt_path, "400001\n1 0 0\n0 1 0\n").unwrap();
        let mut a = args(&out);
        a.from_krt = Some(krt_path.clone());
        a.size = Some((10, 10));
        let m = format!("{:#}", build(&a).unwrap_err());
        assert!(
            m.contains("KRT: line 4") && m.contains(&krt_path.display().to_string()),
            "{m}"
        );
        assert!(!out.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
