//! `fit --device wgpu` (burn's wgpu backend with the GPU march; Mesa's
//! lavapipe in CI) against the CPU: the first step's loss terms equal the CPU
//! run's of the same seed, the loss falls over 30 steps, and a wgpu
//! checkpoint resumes on the CPU where the wgpu run goes on.

#![cfg(feature = "wgpu")]

mod common;

use std::path::Path;

use common::{fit, make_dataset, tmp};

/// The rows of `RUN/losses.csv`: (header, values per iteration).
fn losses(run: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(run.join("losses.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

/// Every term of two loss rows agree to 1e-3 relative; a term that is
/// rounding noise at the start (below 1e-5: the Laplacian of the template
/// itself) agrees to 1e-6.
fn assert_rows_agree(header: &[String], a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a[0], b[0], "{what}: iterations differ");
    for ((name, x), y) in header.iter().zip(a).zip(b).skip(1) {
        let tol = if x.abs().max(y.abs()) < 1e-5 {
            1e-6
        } else {
            1e-3 * x.abs().max(y.abs())
        };
        assert!((x - y).abs() <= tol, "{what}: {name} {x} against {y}");
    }
}

#[test]
fn a_wgpu_fit_starts_as_the_cpu_fit_learns_and_resumes_on_the_cpu() {
    let data = make_dataset(&tmp("wgpu-data"), 12, 4, false);
    let gpu = tmp("wgpu-run");
    let extra = [
        "--preview-every",
        "0",
        "--checkpoint-every",
        "0",
        "--warmup",
        "5",
        "--lr",
        "1e-3",
    ];
    let mut with_device = extra.to_vec();
    with_device.extend(["--device", "wgpu"]);
    fit(&data, &gpu, 30, &with_device);
    let cpu = tmp("wgpu-cpu");
    fit(&data, &cpu, 1, &extra);

    let (header, g) = losses(&gpu);
    let (_, c) = losses(&cpu);
    assert_rows_agree(&header, &g[0], &c[0], "first step, wgpu against cpu");

    let l1 = header.iter().position(|h| h == "l1").unwrap();
    let mean = |rows: &[Vec<f64>]| rows.iter().map(|r| r[l1]).sum::<f64>() / rows.len() as f64;
    let (first, last) = (mean(&g[..5]), mean(&g[25..30]));
    assert!(
        last < 0.9 * first,
        "L1 over 30 wgpu steps: {first} -> {last}"
    );

    // The same checkpoint goes on on the GPU and on the CPU.
    let on_cpu = tmp("wgpu-resumed-on-cpu");
    std::fs::create_dir_all(&on_cpu).unwrap();
    for f in std::fs::read_dir(&gpu).unwrap() {
        let f = f.unwrap().path();
        if f.is_file() {
            std::fs::copy(&f, on_cpu.join(f.file_name().unwrap())).unwrap();
        }
    }
    let mut resume = extra.to_vec();
    resume.push("--resume");
    let mut resume_gpu = resume.clone();
    resume_gpu.extend(["--device", "wgpu"]);
    fit(&data, &gpu, 32, &resume_gpu);
    fit(&data, &on_cpu, 32, &resume);
    let (_, g) = losses(&gpu);
    let (_, c) = losses(&on_cpu);
    assert_eq!(
        (g.len(), c.len()),
        (32, 32),
        "both runs go on from iteration 30"
    );
    for i in 30..32 {
        assert_rows_agree(
            &header,
            &g[i],
            &c[i],
            &format!("iteration {i}, wgpu against cpu"),
        );
    }
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(on_cpu.join("run.json")).unwrap()).unwrap();
    assert_eq!(
        run["devices"],
        serde_json::json!([
            {"from_iteration": 0, "device": "wgpu"},
            {"from_iteration": 30, "device": "cpu"}
        ])
    );
}

/// A CPU run of a wgpu build opens no GPU, resuming included (burn puts an
/// optimizer checkpoint's state on its default device, the first GPU backend
/// compiled in, unless the program pins it to the host): Vulkan's loader,
/// asked to log, says nothing.
#[test]
fn a_cpu_run_of_a_wgpu_build_opens_no_gpu() {
    let data = make_dataset(&tmp("wgpu-cpu-data"), 3, 4, false);
    let run = tmp("wgpu-cpu-run");
    fit(&data, &run, 2, &["--warmup", "0", "--preview-every", "0"]);
    let out = common::bin()
        .env("VK_LOADER_DEBUG", "all")
        .env_remove("BURN_DEVICE")
        .args(common::fit_args(&data, &run, "3"))
        .args(["--warmup", "0", "--resume"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        !stderr.contains("Vulkan Loader"),
        "the CPU resume opened Vulkan: {}",
        &stderr[..stderr.len().min(2000)]
    );
}

/// Without a Vulkan driver wgpu finds no adapter, or falls back to OpenGL,
/// which has no `f32` atomic add: either way the device is refused before a
/// run folder is written, with the reason, and nothing panics.
#[test]
fn a_wgpu_device_without_vulkan_is_refused_with_the_reason() {
    let data = make_dataset(&tmp("wgpu-novk-data"), 2, 4, false);
    let run = tmp("wgpu-novk-run");
    let out = common::bin()
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .args(common::fit_args(&data, &run, "1"))
        .args(["--device", "wgpu"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("device wgpu cannot start") || stderr.contains("device wgpu cannot train"),
        "{stderr}"
    );
    if stderr.contains("cannot train") {
        assert!(stderr.contains("no f32 atomic add"), "{stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!run.exists(), "a run folder was written");
}
