//! One module per subcommand.

pub mod lights;
pub mod plan;
pub mod rig;
pub mod synth;
