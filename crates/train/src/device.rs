//! The device a run computes on: `--device cpu | wgpu | cuda[:N]`.
//!
//! - `cpu`: burn's flex backend on the host's cores (always built).
//! - `wgpu`: burn's cubecl backend over wgpu (Vulkan, Metal, DX12), feature
//!   `wgpu`; the adapter is wgpu's default choice (a discrete GPU first, or
//!   `CUBECL_WGPU_DEFAULT_DEVICE`); Mesa's lavapipe serves where no GPU is.
//! - `cuda[:N]`: burn's cubecl backend over CUDA, GPU `N` (default 0),
//!   feature `cuda`.
//!
//! Opening a device runs one small computation on it and reads the result
//! back, so a device that cannot start (no adapter, no CUDA driver, a build
//! without the feature) is an error that says why, before any run folder is
//! written.

use std::fmt;
use std::str::FromStr;

use anyhow::{Result, bail};
use burn::prelude::*;

/// Where a run's tensors live (parsed from `--device`, recorded in run.json).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TrainDevice {
    /// burn's flex CPU backend.
    #[default]
    Cpu,
    /// burn's cubecl backend over wgpu.
    Wgpu,
    /// burn's cubecl backend over CUDA, GPU index.
    Cuda(usize),
}

impl FromStr for TrainDevice {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "cpu" => Ok(TrainDevice::Cpu),
            "wgpu" => Ok(TrainDevice::Wgpu),
            "cuda" => Ok(TrainDevice::Cuda(0)),
            _ => match s.strip_prefix("cuda:").map(str::parse::<usize>) {
                Some(Ok(n)) => Ok(TrainDevice::Cuda(n)),
                _ => bail!("unknown device {s:?}: expected cpu, wgpu, cuda or cuda:N"),
            },
        }
    }
}

impl fmt::Display for TrainDevice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrainDevice::Cpu => f.write_str("cpu"),
            TrainDevice::Wgpu => f.write_str("wgpu"),
            TrainDevice::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl TrainDevice {
    /// True for the devices whose march op runs as GPU kernels.
    pub fn is_gpu(&self) -> bool {
        !matches!(self, TrainDevice::Cpu)
    }

    /// Opens the device (without autodiff; add `.autodiff()` to train on it).
    ///
    /// # Errors
    /// When this build lacks the device's feature, or the device cannot
    /// start: the message names the device and what failed.
    pub fn open(&self) -> Result<Device> {
        let device = match self {
            TrainDevice::Cpu => Device::flex(),
            TrainDevice::Wgpu => open_wgpu()?,
            TrainDevice::Cuda(n) => open_cuda(*n)?,
        };
        probe(&device).map_err(|why| {
            let hint = match self {
                TrainDevice::Cpu => "",
                TrainDevice::Wgpu => {
                    " (no GPU adapter, nor Mesa's lavapipe: on Debian `apt install libvulkan1 mesa-vulkan-drivers`)"
                }
                TrainDevice::Cuda(_) => " (is the NVIDIA driver installed, and is the GPU index right?)",
            };
            anyhow::anyhow!("device {self} cannot start: {why}{hint}")
        })?;
        Ok(device)
    }
}

/// wgpu's default adapter, initialised at its first use (the probe): one
/// runtime per process, shared by every open.
#[cfg(feature = "wgpu")]
fn open_wgpu() -> Result<Device> {
    Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice))
}

#[cfg(not(feature = "wgpu"))]
fn open_wgpu() -> Result<Device> {
    bail!(
        "device wgpu: this travatar-train was built without the `wgpu` feature (build it with `cargo build --release -p travatar-train --features wgpu`)"
    )
}

#[cfg(feature = "cuda")]
fn open_cuda(n: usize) -> Result<Device> {
    Ok(Device::cuda(n))
}

#[cfg(not(feature = "cuda"))]
fn open_cuda(n: usize) -> Result<Device> {
    bail!(
        "device cuda:{n}: this travatar-train was built without the `cuda` feature (build it with `cargo build --release -p travatar-train --features cuda`; it needs the CUDA driver at run time)"
    )
}

/// Runs `1 + 2` on `device` and reads it back; a backend that cannot start
/// panics inside burn, and the panic's message is the reason returned.
fn probe(device: &Device) -> std::result::Result<(), String> {
    let device = device.clone();
    let run = move || {
        let t = Tensor::<1>::from_floats([1.0f32, 2.0], &device);
        t.sum().into_scalar::<f32>()
    };
    match std::panic::catch_unwind(run) {
        Ok(v) if (v - 3.0).abs() < 1e-6 => Ok(()),
        Ok(v) => Err(format!("a test sum gave {v}, expected 3")),
        Err(p) => Err(p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the backend panicked".into())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse_and_print_as_the_flag_spells_them() {
        for (s, d) in [
            ("cpu", TrainDevice::Cpu),
            ("wgpu", TrainDevice::Wgpu),
            ("cuda:0", TrainDevice::Cuda(0)),
            ("cuda:3", TrainDevice::Cuda(3)),
        ] {
            assert_eq!(s.parse::<TrainDevice>().unwrap(), d);
            assert_eq!(d.to_string(), s);
        }
        assert_eq!("cuda".parse::<TrainDevice>().unwrap(), TrainDevice::Cuda(0));
        let e = "tpu".parse::<TrainDevice>().unwrap_err().to_string();
        assert!(e.contains("tpu") && e.contains("cuda:N"), "{e}");
        assert!("cuda:x".parse::<TrainDevice>().is_err());
    }

    #[test]
    fn the_cpu_device_opens() {
        TrainDevice::Cpu.open().unwrap();
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_device_this_build_lacks_says_which_feature_it_needs() {
        let e = TrainDevice::Cuda(1).open().unwrap_err().to_string();
        assert!(e.contains("cuda:1") && e.contains("--features cuda"), "{e}");
    }
}
