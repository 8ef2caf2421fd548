//! Template mesh.
