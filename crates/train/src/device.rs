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
        if self.is_gpu() && !has_float_atomic_add(&device) {
            bail!(
                "device {self} cannot train: its adapter{} has no f32 atomic add, which the \
                 GPU march's backward needs (on Vulkan: shaderBufferFloat32AtomicAdd of \
                 VK_EXT_shader_atomic_float, which Mesa's lavapipe has; wgpu's OpenGL \
                 fallback has none: install the GPU's Vulkan driver, or train with \
                 --device cpu)",
                adapter(&device).map_or(String::new(), |n| format!(" {n:?}"))
            );
        }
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

/// Runs `1 + 2` and a small convolution (the kernels a step leans on) on
/// `device` and reads them back; a backend that cannot start panics inside
/// burn or fails the read, and that message (its first line) is the reason
/// returned, after the adapter's name where the backend gives one. (wgpu
/// can fall back to an OpenGL adapter where no Vulkan driver is installed,
/// on which a sum runs but burn's convolutions do not.)
fn probe(device: &Device) -> std::result::Result<(), String> {
    let device = device.clone();
    let run = {
        let device = device.clone();
        move || -> std::result::Result<(), String> {
            let t = Tensor::<1>::from_floats([1.0f32, 2.0], &device);
            let v = t.sum().into_scalar::<f32>();
            if (v - 3.0).abs() > 1e-6 {
                return Err(format!("a test sum gave {v}, expected 3"));
            }
            let x = Tensor::<4>::ones([1, 2, 5, 5], &device);
            let w = Tensor::<4>::ones([3, 2, 3, 3], &device);
            let y = burn::tensor::module::conv2d(
                x,
                w,
                None,
                burn::tensor::ops::ConvOptions::new([1, 1], [1, 1], [1, 1], 1),
            );
            let got = y
                .sum()
                .try_into_data()
                .map_err(|e| format!("a test convolution failed: {e}"))?
                .try_to_vec::<f32>()
                .map_err(|e| format!("a test convolution's result: {e:?}"))?;
            // Per output channel: 9 taps x 2 channels inside, fewer at the
            // border: 2 x (9 x 9 + 12 x 6 + 4 x 4) = 338.
            let want = 3.0 * 338.0;
            if (got[0] - want).abs() > 1e-3 {
                return Err(format!(
                    "a test convolution gave {}, expected {want}",
                    got[0]
                ));
            }
            Ok(())
        }
    };
    let result = match std::panic::catch_unwind(run) {
        Ok(r) => r,
        Err(p) => Err(p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the backend panicked".into())),
    };
    result.map_err(|why| {
        let first = why.lines().next().unwrap_or_default().to_string();
        match adapter(&device) {
            Some(name) => format!("on adapter {name:?}: {first}"),
            None => first,
        }
    })
}

/// True when `device` has a native `f32` atomic add, the GPU march's
/// gradient accumulation (also true of the CPU, which needs none).
#[cfg(any(feature = "wgpu", feature = "cuda"))]
pub fn has_float_atomic_add(device: &Device) -> bool {
    use cubecl::features::AtomicUsage;
    use cubecl::ir::{ElemType, FloatKind, Type};
    match device.clone().inner().as_dispatch() {
        burn::backend::DispatchDevice::Cube(d) => d
            .client()
            .properties()
            .atomic_type_usage(Type::atomic(ElemType::Float(FloatKind::F32)))
            .contains(AtomicUsage::Add),
        _ => true,
    }
}

/// True: a build without GPU backends opens only the CPU.
#[cfg(not(any(feature = "wgpu", feature = "cuda")))]
pub fn has_float_atomic_add(_: &Device) -> bool {
    true
}

/// The adapter's name where the backend reports one (it opens the device:
/// called only once a probe has run on it).
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn adapter(device: &Device) -> Option<String> {
    std::panic::catch_unwind(|| device.identity().map(|i| i.name))
        .ok()
        .flatten()
}

#[cfg(not(any(feature = "wgpu", feature = "cuda")))]
fn adapter(_: &Device) -> Option<String> {
    None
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
