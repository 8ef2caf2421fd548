//! Primitive layout.
