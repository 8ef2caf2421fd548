//! One module per subcommand.

pub mod lights;
pub mod plan;
pub mod render_scene;
pub mod rig;
