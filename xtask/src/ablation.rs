//! `cargo xtask ablation [--preset small|tiny] [--iters N] [--jobs J]
//! [--out DIR]`: the paper's Table 2 (section 5.4) on the synthetic
//! subject, from scratch, in one command.
//!
//! 1. Two synthetic captures of the same subject and performance: `data`
//!    lit by the paper's group patterns and `data-env` by the stage playing
//!    back the training environments (`synth --train-light env`); their
//!    test frames are the same images.
//! 2. Five fits: `ours`, `nl`, `nl-lcl` and `nl-ts` on `data` (nl-ts's
//!    teacher is the `ours` run, so it starts when that finishes), `nl-env`
//!    on `data-env`; `--jobs` at a time, sharing the cores. An existing run
//!    is resumed (exactly) up to `--iters`, so an interrupted ablation
//!    continues where it stopped.
//! 3. `eval` of every run on the test frames (relighting under studio,
//!    sunset, forest), each eval's JSON in `eval/`, and the table in
//!    `table.md` in `--out` (also printed).

use crate::setup;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// The variants in table order: (run name, variant, env-lit data, teacher).
const RUNS: &[(&str, &str, bool, Option<&str>)] = &[
    ("nl", "nl", false, None),
    ("nl-env", "nl-env", true, None),
    ("nl-lcl", "nl-lcl", false, None),
    ("nl-ts", "nl-ts", false, Some("ours")),
    ("ours", "ours", false, None),
];

/// The test maps, in column order.
const MAPS: &[&str] = &["studio", "sunset", "forest"];

struct Options {
    preset: String,
    iters: u64,
    jobs: usize,
    out: PathBuf,
}

fn parse(args: &[String]) -> Result<Options> {
    let mut o = Options {
        preset: "small".into(),
        iters: 1500,
        jobs: 2,
        out: setup::target_dir().join("ablation"),
    };
    let mut it = args.iter();
    let number = |v: Option<&String>, flag: &str| -> Result<u64> {
        v.with_context(|| format!("{flag} needs a number"))?
            .parse()
            .ok()
            .filter(|&n| n > 0)
            .with_context(|| format!("{flag} needs a positive number"))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--preset" => {
                o.preset = it.next().context("--preset needs tiny or small")?.clone();
                if !matches!(o.preset.as_str(), "tiny" | "small") {
                    bail!("--preset {}: expected tiny or small", o.preset);
                }
            }
            "--iters" => o.iters = number(it.next(), "--iters")?,
            "--jobs" => o.jobs = number(it.next(), "--jobs")? as usize,
            "--out" => o.out = it.next().context("--out needs a folder")?.into(),
            other => bail!(
                "unknown ablation option {other} (expected --preset tiny|small, --iters N, --jobs J, --out DIR)"
            ),
        }
    }
    Ok(o)
}

/// The release binary `name` of the workspace.
fn binary(name: &str) -> PathBuf {
    setup::target_dir().join("release").join(name)
}

/// Starts `cmd` with its stderr (and its stdout, unless given `stdout`)
/// in `log`.
fn spawn_logged(cmd: &mut Command, log: &Path, stdout: Option<&Path>) -> Result<Child> {
    let f = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let out = match stdout {
        Some(p) => std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        None => f.try_clone()?,
    };
    cmd.stdout(out)
        .stderr(f)
        .spawn()
        .with_context(|| format!("starting {:?}", cmd.get_program()))
}

fn finish(mut child: Child, log: &Path, what: &str) -> Result<()> {
    let status = child.wait()?;
    if !status.success() {
        bail!(
            "{what} failed ({status}); its output is in {}",
            log.display()
        );
    }
    Ok(())
}

/// The synthetic capture `dir` (kept if it is already complete).
fn synth(o: &Options, dir: &Path, env: bool, logs: &Path) -> Result<()> {
    if dir.join("dataset.json").is_file() {
        eprintln!("xtask: ablation: reusing the capture {}", dir.display());
        return Ok(());
    }
    let mut c = Command::new(binary("travatar-capture"));
    c.args(["synth", "--preset", &o.preset, "--quiet", "--out"])
        .arg(dir);
    if env {
        c.args(["--train-light", "env"]);
    }
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    eprintln!("xtask: ablation: capturing {}", dir.display());
    // The capture is parallel: all cores.
    let log = logs.join(format!("synth-{name}.log"));
    let f = std::fs::File::create(&log)?;
    let status = c.stdout(f.try_clone()?).stderr(f).status()?;
    if !status.success() {
        bail!(
            "the capture {name} failed ({status}); see {}",
            log.display()
        );
    }
    Ok(())
}

/// The `fit` command of run `name`.
fn fit_command(
    o: &Options,
    name: &str,
    variant: &str,
    data: &Path,
    teacher: Option<&Path>,
) -> Command {
    let run = o.out.join("runs").join(name);
    let mut c = Command::new(binary("travatar-train"));
    c.args(["fit", "--data"])
        .arg(data)
        .args(["--preset", &o.preset, "--variant", variant, "--out"])
        .arg(&run)
        .args(["--iters", &o.iters.to_string()])
        .args(["--warmup", "100", "--checkpoint-every", "250", "--quiet"]);
    if run.join("checkpoint.bin").is_file() {
        c.arg("--resume");
    } else if let Some(t) = teacher {
        c.arg("--teacher").arg(t);
    }
    c
}

/// Trains every run, `jobs` at a time (nl-ts after its teacher).
fn train_all(o: &Options, data: &Path, data_env: &Path, logs: &Path) -> Result<()> {
    std::fs::create_dir_all(o.out.join("runs"))?;
    let mut pending: Vec<&(&str, &str, bool, Option<&str>)> = RUNS.iter().collect();
    // The teacher first, so that its student is not the last to start.
    pending.sort_by_key(|r| r.0 != "ours");
    let mut running: Vec<(&str, Child, PathBuf, Instant)> = Vec::new();
    // The cores shared among the jobs.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / o.jobs).max(1);
    let mut done: Vec<&str> = Vec::new();
    while !pending.is_empty() || !running.is_empty() {
        while running.len() < o.jobs {
            let Some(k) = pending
                .iter()
                .position(|r| r.3.is_none_or(|t| done.contains(&t)))
            else {
                break;
            };
            let (name, variant, env, teacher) = *pending.remove(k);
            let teacher = teacher.map(|t| o.out.join("runs").join(t));
            let d = if env { data_env } else { data };
            let log = logs.join(format!("fit-{name}.log"));
            let mut c = fit_command(o, name, variant, d, teacher.as_deref());
            c.env("RAYON_NUM_THREADS", threads.to_string());
            eprintln!("xtask: ablation: fitting {name} ({} iterations)", o.iters);
            running.push((name, spawn_logged(&mut c, &log, None)?, log, Instant::now()));
        }
        std::thread::sleep(Duration::from_millis(500));
        let mut k = 0;
        while k < running.len() {
            if running[k].1.try_wait()?.is_some() {
                let (name, child, log, t0) = running.remove(k);
                finish(child, &log, &format!("fit {name}"))?;
                eprintln!(
                    "xtask: ablation: {name} done in {:.0} s",
                    t0.elapsed().as_secs_f64()
                );
                done.push(name);
            } else {
                k += 1;
            }
        }
    }
    Ok(())
}

/// One row of the table: foreground (head) figures, the whole image's beside them.
struct Row {
    name: &'static str,
    iteration: u64,
    /// Relight foreground MAE, PSNR, SSIM.
    relight: [f64; 3],
    /// Relight foreground MAE per map.
    maps: Vec<f64>,
    /// Novel-view foreground SSIM.
    novel_ssim: f64,
    /// Relight MAE and novel-view SSIM of the whole image.
    whole: [f64; 2],
}

fn read_row(name: &'static str, path: &Path) -> Result<Row> {
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("{}: not the JSON of travatar-train eval", path.display()))?;
    let num = |split: &str, keys: &[&str]| -> Result<f64> {
        keys.iter()
            .fold(&v["splits"][split], |node, k| &node[k])
            .as_f64()
            .with_context(|| format!("{}: no splits.{split}.{}", path.display(), keys.join(".")))
    };
    let fg = |split: &str, key: &str| num(split, &["foreground", key]);
    Ok(Row {
        name,
        iteration: v["iteration"].as_u64().unwrap_or(0),
        relight: [
            fg("relight", "mae")?,
            fg("relight", "psnr")?,
            fg("relight", "ssim")?,
        ],
        maps: MAPS
            .iter()
            .map(|m| fg(&format!("relight:{m}"), "mae"))
            .collect::<Result<_>>()?,
        novel_ssim: fg("novel_view", "ssim")?,
        whole: [num("relight", &["mae"])?, num("novel_view", &["ssim"])?],
    })
}

/// The table as Markdown.
fn markdown(rows: &[Row], o: &Options) -> String {
    let mut s = format!(
        "Relighting the held-out expressions under {} (synthetic subject, `{}` preset, {} iterations each; MAE in 0..255, on the head: the foreground of `travatar-train eval`, with the whole image's relight MAE and novel-view SSIM at the end)\n\n",
        MAPS.join(", "),
        o.preset,
        o.iters
    );
    s.push_str("| variant | relight fg MAE | fg PSNR | fg SSIM |");
    for m in MAPS {
        s.push_str(&format!(" fg MAE {m} |"));
    }
    s.push_str(" novel-view fg SSIM | relight MAE (whole) | novel-view SSIM (whole) | iterations |\n|---|---|---|---|");
    s.push_str(&"---|".repeat(MAPS.len()));
    s.push_str("---|---|---|---|\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.3} |",
            r.name, r.relight[0], r.relight[1], r.relight[2]
        ));
        for m in &r.maps {
            s.push_str(&format!(" {m:.2} |"));
        }
        s.push_str(&format!(
            " {:.3} | {:.2} | {:.3} | {} |\n",
            r.novel_ssim, r.whole[0], r.whole[1], r.iteration
        ));
    }
    s
}

/// Runs the ablation with `args`.
pub fn run(args: &[String]) -> Result<()> {
    let o = parse(args)?;
    let start = Instant::now();
    let logs = o.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    eprintln!("xtask: ablation: building travatar-capture and travatar-train (release)");
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(setup::root())
        .args([
            "build",
            "--release",
            "--quiet",
            "-p",
            "travatar-capture",
            "-p",
            "travatar-train",
        ])
        .status()
        .context("running cargo build")?;
    if !status.success() {
        bail!("building the release binaries failed ({status})");
    }
    let (data, data_env) = (o.out.join("data"), o.out.join("data-env"));
    synth(&o, &data, false, &logs)?;
    synth(&o, &data_env, true, &logs)?;
    train_all(&o, &data, &data_env, &logs)?;
    std::fs::create_dir_all(o.out.join("eval"))?;
    let mut rows = Vec::new();
    for (name, ..) in RUNS {
        let json = o.out.join("eval").join(format!("{name}.json"));
        let mut c = Command::new(binary("travatar-train"));
        c.args(["eval", "--quiet", "--run"])
            .arg(o.out.join("runs").join(name))
            .arg("--data")
            .arg(&data);
        eprintln!("xtask: ablation: evaluating {name}");
        let log = logs.join(format!("eval-{name}.log"));
        let child = spawn_logged(&mut c, &log, Some(&json))?;
        finish(child, &log, &format!("eval {name}"))?;
        rows.push(read_row(name, &json)?);
    }
    let table = markdown(&rows, &o);
    let md = o.out.join("table.md");
    let tmp = md.with_extension("md.tmp");
    std::fs::write(&tmp, &table).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &md).with_context(|| format!("writing {}", md.display()))?;
    println!("{table}");
    eprintln!(
        "xtask: ablation done in {:.0} min: {} (runs, eval JSON and logs beside it)",
        start.elapsed().as_secs_f64() / 60.0,
        md.display()
    );
    Ok(())
}
