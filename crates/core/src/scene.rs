//! Scene file.
