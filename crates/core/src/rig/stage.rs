//! Generator of the paper's light stage.
