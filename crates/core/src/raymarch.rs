//! Reference ray marcher.
