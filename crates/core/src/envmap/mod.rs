//! Environment lighting.
