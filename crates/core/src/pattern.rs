//! Light patterns.
