//! Which decoder runs an avatar, and when a view change is worth a decode.

use bevy::prelude::*;

/// Where avatars are decoded: a resource (every avatar; absent: `Auto`),
/// and one avatar's choice over it as an [`AvatarDecodeBackend`].
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DecodeBackend {
    /// On the render device when the render plugin runs on a hardware
    /// adapter and the package's graph and sizes fit it; else through ONNX
    /// Runtime: on a software adapter (lavapipe: compute emulated on the CPU
    /// is slower there than ONNX Runtime, docs/performance.md), and after
    /// the GPU decoder refuses the package (logged once). Without ONNX
    /// Runtime, on the render device whatever it is.
    #[default]
    Auto,
    /// On the render device as WGSL compute (`crate::gpu_decode`), writing
    /// the marcher's buffers directly; a package it refuses is not shown
    /// (its error is reported).
    Gpu,
    /// Through ONNX Runtime on the CPU, composed on the CPU and uploaded
    /// (the avatar gets an [`crate::AvatarPrimitives`]).
    Ort,
}

impl DecodeBackend {
    /// `auto`, `gpu` or `ort` (the examples' `--decode`).
    pub fn parse(s: &str) -> Result<DecodeBackend, String> {
        match s {
            "auto" => Ok(DecodeBackend::Auto),
            "gpu" => Ok(DecodeBackend::Gpu),
            "ort" => Ok(DecodeBackend::Ort),
            _ => Err(format!("--decode {s}: expected auto, gpu or ort")),
        }
    }
}

/// One avatar's [`DecodeBackend`], over the resource's.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct AvatarDecodeBackend(pub DecodeBackend);

/// The smallest change of an avatar's view direction (degrees) that
/// decodes it again (its appearance depends on the view); smaller turns
/// keep the last decode. A resource; absent: 1 degree.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct ViewRedecodeAngle(pub f32);

impl Default for ViewRedecodeAngle {
    fn default() -> Self {
        ViewRedecodeAngle(1.0)
    }
}

impl ViewRedecodeAngle {
    /// True when `new` is farther than the angle from `last` (unit vectors).
    pub fn exceeded(&self, last: [f32; 3], new: [f32; 3]) -> bool {
        let d = (last[0] * new[0] + last[1] * new[1] + last[2] * new[2]).clamp(-1.0, 1.0);
        d.acos().to_degrees() > self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_angle_threshold() {
        let a = ViewRedecodeAngle::default();
        let z = [0.0, 0.0, 1.0];
        let turned = |deg: f32| {
            let r = deg.to_radians();
            [r.sin(), 0.0, r.cos()]
        };
        assert!(!a.exceeded(z, turned(0.5)));
        assert!(a.exceeded(z, turned(1.5)));
        assert!(!a.exceeded(z, z));
        assert_eq!(DecodeBackend::parse("gpu"), Ok(DecodeBackend::Gpu));
        assert!(DecodeBackend::parse("cuda").is_err());
    }
}
